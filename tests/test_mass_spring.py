"""The mass_spring engine: lattice calibration, time step, drive, drag, floor, failures, f32.

Durations are shortened with preset.replace(duration=..., settle_time=...) to keep this quick.
"""
import math

import numpy as np
import pytest

from taichi_softbot import Morphology, SimulationError, Simulator, backend, load_preset
from taichi_softbot.engines import ENGINES
from taichi_softbot.engines.base import NONFINITE, OK, RUNAWAY, BatchInput
from taichi_softbot.engines.mass_spring.lattice import build_lattice, stable_dt
from taichi_softbot.engines.mass_spring import MassSpringEngine

PHYS = load_preset("physical")


def test_registered():
    assert ENGINES.get("mass_spring") is MassSpringEngine
    assert PHYS.engine == "mass_spring"


def _lattice(mats, body=False, preset=PHYS):
    mats = np.asarray(mats, dtype=np.uint8)
    z = np.zeros(mats.shape)
    return build_lattice(mats, np.zeros(mats.shape, bool), z, z, preset, body)


def _strain_energy(lat, strain):
    """Spring energy of the lattice under the affine displacement u = strain . x."""
    x = lat.x0 @ (np.eye(3) + strain).T
    i, j = lat.springs.T
    ext = np.linalg.norm(x[j] - x[i], axis=1) - lat.l0
    return 0.5 * np.sum(lat.k * ext ** 2)


@pytest.mark.parametrize("body", [False, True])
def test_lattice_has_the_materials_youngs_modulus_and_poisson_quarter(body):
    # every voxel carries its own share of each spring, so under an affine strain the lattice's
    # energy is exactly the continuum energy density times the voxel volume, surface included
    n = 3
    lat = _lattice(np.ones((n, n, n)), body)
    V = n ** 3 * PHYS.voxel_size ** 3
    E, nu, eps = PHYS.youngs_modulus, 0.25, 1e-6
    uniaxial = np.diag([eps, -nu * eps, -nu * eps])           # uniaxial stress along x
    assert _strain_energy(lat, uniaxial) / V == pytest.approx(0.5 * E * eps ** 2, rel=1e-4)
    # the same uniaxial stress along the face diagonal (1, 1, 0): isotropy
    r = np.array([[1, -1, 0], [1, 1, 0], [0, 0, math.sqrt(2)]]) / math.sqrt(2)
    rotated = r @ uniaxial @ r.T
    assert _strain_energy(lat, rotated) / V == pytest.approx(0.5 * E * eps ** 2, rel=1e-4)
    # a wrong Poisson ratio costs more energy (uniaxial stress minimises it at nu = 1/4)
    other = np.diag([eps, -0.35 * eps, -0.35 * eps])
    assert _strain_energy(lat, other) > 1.01 * _strain_energy(lat, uniaxial)
    # simple shear: G = E / (2 (1 + 1/4))
    shear = np.zeros((3, 3))
    shear[0, 1] = shear[1, 0] = eps / 2
    G = E / 2.5
    assert _strain_energy(lat, shear) / V == pytest.approx(0.5 * G * eps ** 2, rel=1e-4)


def test_lattice_masses_springs_and_sharing():
    lat = _lattice(np.ones((2, 2, 2)))
    L, E = PHYS.voxel_size, PHYS.youngs_modulus
    assert lat.mass.sum() == pytest.approx(8 * PHYS.voxel_mass)
    assert lat.mass.max() == pytest.approx(PHYS.voxel_mass)       # the centre node: 8 corners
    assert lat.mass[lat.mass > 0].min() == pytest.approx(PHYS.voxel_mass / 8)
    # 2x2x2 voxels: 3 * 2 * 3 * 3 = 54 edges and 6 * 2 * 3 * 3 * 2 / 2 ... face diagonals
    edges = np.isclose(lat.l0, L).sum()
    faces = np.isclose(lat.l0, L * math.sqrt(2)).sum()
    assert edges == 54 and faces == 2 * 3 * (2 * 2 * 3)
    # the edges through the centre node are shared by 4 voxels: K = 0.4 E L
    assert lat.k.max() == pytest.approx(0.4 * E * L)
    assert lat.k.min() == pytest.approx(0.1 * E * L)                # outer edges: one voxel
    assert len(lat.k) == len(np.unique(lat.springs, axis=0))


def test_time_step_rule():
    backend.init("cpu", "f64")
    p = PHYS
    eng = MassSpringEngine(p, 1, (20, 8, 8))
    batch = Simulator(p).prepare(Morphology.block(material=1), np.zeros((1, 20, 8, 8)))
    dt = eng.time_step(batch)
    lat = _lattice(np.ones((20, 8, 8)))
    k_max, m_min = lat.k.max(), lat.mass[lat.mass > 0].min()
    # the physical preset's Kelvin-Voigt dashpots bind: dt_fraction / (KV_RATE tau k_max / m_min)
    from taichi_softbot.engines.mass_spring.lattice import KV_RATE
    tau = p.material_viscosity / p.youngs_modulus
    assert dt == pytest.approx(p.dt_fraction / (KV_RATE * tau * k_max / m_min), rel=1e-12)
    assert dt == pytest.approx(6.36312e-6, rel=1e-5)
    elastic = stable_dt(p.replace(material_viscosity=0.0), [p.youngs_modulus], [p.density])
    assert elastic == pytest.approx(p.dt_fraction / (2 * math.pi * math.sqrt(k_max / m_min)),
                                    rel=1e-12)
    assert elastic == pytest.approx(1.13241e-5, rel=1e-4)
    # refinement: the elastic rule scales as 1 / n, the dashpots' as 1 / n^2
    E, rho = [p.youngs_modulus], [p.density]
    for n in (2, 3):
        assert stable_dt(p.replace(material_viscosity=0.0, nodes_per_edge=n), E, rho) == \
            pytest.approx(elastic / n, rel=1e-12)
        assert stable_dt(p.replace(nodes_per_edge=n), E, rho) == pytest.approx(dt / n ** 2,
                                                                            rel=1e-12)
    assert stable_dt(p.replace(dt=2e-6), E, rho) == 2e-6


def test_uniform_expansion_moves_the_free_end_by_strain_times_length():
    # all-active beam, phase 0 everywhere, no gravity: at t' = T/4 every voxel edge is
    # L (1 + a); 4 Hz is far below the axial mode (~90 Hz), so the x=19 centres sit at about
    # 0.01 + 0.185 (1 + a)
    p = PHYS.replace(settle_time=0.0, duration=0.07, gravity=0.0)
    backend.init("cpu", "f64")
    eng = MassSpringEngine(p, 1, (20, 8, 8))
    eng.reset(Simulator(p).prepare(Morphology.block(material=3), np.zeros((1, 20, 8, 8))))
    eng.advance(round(p.actuation_period / 4 / eng.dt) + 1)
    dx = eng.free_end()[0, 0] - 0.195
    assert dx == pytest.approx(0.185 * p.actuation_amplitude, rel=0.05)


def loose_block(anchor_z: int, name: str) -> Morphology:
    """A free 2x2x2 passive block at x = 3..4 of a 6x3x3 canvas, not touching the one clamped
    voxel (0, 0, anchor_z) that makes the morphology valid: a body moved only by external
    forces."""
    mats = np.zeros((6, 3, 3), np.uint8)
    mats[0, 0, anchor_z] = 1
    mats[3:5, 0:2, 0:2] = 1
    fr = np.zeros(mats.shape, bool)
    fr[0, 0, anchor_z] = True
    return Morphology(mats, fixed_region=fr, name=name)


def test_fluid_drag_and_ground_damping_terminal_velocity():
    # a 2x2x2 block not connected to its clamped voxel falls; terminal speed where weight
    # equals drag: quadratic 0.5 rho C_d A v^2 on the bottom face plus linear 3 mu / L per
    # exposed area, and (second case) the ground dashpots 2 zeta sqrt(m E L) per voxel
    m = loose_block(anchor_z=0, name="drop")
    L, mg = PHYS.voxel_size, 8 * PHYS.voxel_mass * PHYS.gravity
    c_lin = 3 * 1e-3 / L * 24 * L * L                  # viscosity 1e-3 Pa s
    for gd, rho_f in [(0.0, 1000.0), (0.01, 0.0)]:
        p = PHYS.replace(settle_time=0.0, duration=0.3, sample_interval=0.01, global_damping=gd,
                         fluid_density=rho_f, viscosity=1e-3, free_end=[3, 0, 0])
        res = Simulator(p).run(m, np.zeros((1, 6, 3, 3)))
        assert res.ok.all()
        v = -np.diff(res.trace[0, -3:, 3]) / np.diff(res.trace[0, -3:, 0])
        q = 0.5 * rho_f * PHYS.drag_coefficient * 4 * L * L
        c = c_lin + 8 * 2 * gd * math.sqrt(PHYS.voxel_mass * PHYS.youngs_modulus * L)
        v_t = (-c + math.sqrt(c * c + 4 * q * mg)) / (2 * q) if q > 0 else mg / c
        assert v == pytest.approx(v_t, rel=0.01)


def test_floor_stops_the_sag():
    # floor 0.3 mm below the beam: the free sag (~0.65 mm) is stopped near the floor
    p = PHYS.replace(settle_time=0.1, duration=0.01, floor=True, floor_height=-3e-4)
    backend.init("cpu", "f64")
    eng = MassSpringEngine(p, 1, (20, 8, 8))
    eng.reset(Simulator(p).prepare(Morphology.block(material=1), np.zeros((1, 20, 8, 8))))
    eng.advance(int(0.1 / eng.dt))
    z = eng.positions()[0, :, 2]
    assert z.min() < -1e-4                                   # it reached the floor
    # penalty penetration: at most the beam's weight over the tip nodes' stiffness
    assert z.min() > -3e-4 - 1e-4


def _batch(materials, phases, preset):
    return Simulator(preset).prepare(materials, phases)


def test_failed_pair_is_frozen_and_the_others_are_unaffected():
    # a strongly driven block runs past a tight runaway limit; the passive beam beside it
    # does not, and its trace is bit-identical to running it alone
    p = PHYS.replace(settle_time=0.0, duration=0.03, runaway_limit=0.5)
    sim = Simulator(p)
    ph = np.full((2, 20, 8, 8), 0.25)
    pair = sim.run([Morphology.block(material=3), Morphology.block(material=1)], ph)
    assert list(pair.status_code) == [RUNAWAY, OK]
    assert 0 < pair.fail_time[0] < 0.03
    assert np.isnan(pair.trace[0, -1]).any() and np.isfinite(pair.trace[1]).all()
    alone = sim.run(Morphology.block(material=1), ph[:1])
    assert np.array_equal(alone.trace[0], pair.trace[1])
    assert pair.fitness("dz")[0] != pair.fitness("dz")[0]     # NaN fitness for the failed one


def test_nonfinite_state_is_reported():
    p = PHYS.replace(settle_time=0.0, duration=0.002)
    backend.init("cpu", "f64")
    eng = MassSpringEngine(p, 2, (20, 8, 8))
    good = _batch([Morphology.block(material=3)] * 2, np.zeros((2, 20, 8, 8)), p)
    bad = BatchInput(good.materials, good.fixed, good.phases.copy(), good.free_end)
    bad.phases[0, 5, 3, 3] = np.nan               # bypasses the Simulator's input check
    raw = eng.run(bad)
    assert list(raw.status) == [NONFINITE, OK]
    assert raw.fail_time[0] == pytest.approx(eng.dt)
    assert np.isnan(raw.fail_time[1])


def test_unknown_self_collision_is_a_one_line_error():
    backend.init("cpu", "f64")
    p = PHYS.replace()
    p.self_collision = "sticky"        # bypasses the preset's Literal check
    with pytest.raises(SimulationError, match="unknown self_collision 'sticky'"):
        MassSpringEngine(p, 1, (20, 8, 8))


@pytest.mark.slow
def test_envelope_pushes_diagonal_surface_voxels_apart_at_rest(catheter_2):
    # Voxelyze's 1.5 L spheres: surface voxels diagonal across an empty cell (1.41 L apart,
    # more than 3 bonds away) overlap at rest, so a SAM moves with the drive and gravity off;
    # with "off" or real "contact" nothing touches and it stays exactly at rest
    moved = {}
    for mode in ("off", "contact", "envelope"):
        p = PHYS.replace(settle_time=0.0, duration=0.004, sample_interval=0.001, gravity=0.0,
                         actuation_amplitude=0.0, self_collision=mode)
        res = Simulator(p).run(catheter_2, np.zeros((1, 20, 8, 8)))
        moved[mode] = np.abs(res.trace[0, -1, 1:] - res.trace[0, 0, 1:]).max()
    assert moved["off"] == 0 and moved["contact"] == 0
    assert moved["envelope"] > 1e-5


def test_contact_catches_a_falling_block_on_a_clamped_plate():
    # a 2x2x2 block one empty layer above a clamped 3x3 plate falls and comes to rest on it:
    # its bottom voxel centres end one voxel edge above the plate's (1.5 L), less the tiny
    # penalty overlap; without self-collision it falls into the plate (terminal speed ~7 cm/s,
    # set by the ground damping)
    mats = np.zeros((3, 3, 4), np.uint8)
    mats[:, :, 0] = 1
    mats[0:2, 0:2, 2:4] = 1
    fr = np.zeros(mats.shape, bool)
    fr[:, :, 0] = True
    m = Morphology(mats, fixed_region=fr, name="catch")
    z = {}
    for mode in ("contact", "off"):
        p = PHYS.replace(settle_time=0.0, duration=0.3, sample_interval=0.05,
                         self_collision=mode, free_end=[0, 0, 2])
        res = Simulator(p).run(m, np.zeros((1,) + mats.shape))
        z[mode] = res.trace[0, -1, 3]
    L = PHYS.voxel_size
    assert z["contact"] == pytest.approx(1.5 * L, abs=2e-5)
    assert z["off"] < 1.1 * L


def test_reuse_gives_identical_results(rng):
    p = PHYS.replace(settle_time=0.002, duration=0.005)
    sim = Simulator(p)
    m = Morphology.with_shell(rng.choice([0, 1, 3], size=(18, 6, 6)).astype(np.uint8))
    ph = rng.uniform(0, 1, (1, 20, 8, 8))
    a = sim.run(m, ph)
    sim.run(Morphology.block(material=3), np.full((1, 20, 8, 8), 0.3))   # something else between
    b = sim.run(m, ph)
    assert np.array_equal(a.trace, b.trace)


@pytest.mark.slow
def test_f32_agrees_with_f64():
    p64 = PHYS.replace(settle_time=0.0, duration=0.03)
    p32 = p64.replace(precision="f32")
    ph = np.full((1, 20, 8, 8), 0.25)
    m = Morphology.with_shell(name="full")
    r64 = Simulator(p64).run(m, ph)
    r32 = Simulator(p32).run(m, ph)
    backend.init("cpu", "f64")   # back to the project default for the tests that follow
    d64 = r64.trace[0, :, 1:] - r64.trace[0, :1, 1:]
    d32 = r32.trace[0, :, 1:] - r32.trace[0, :1, 1:]
    assert np.abs(d64).max() > 1e-3
    assert np.abs(d32 - d64).max() < 1e-3 * np.abs(d64).max()


def test_floor_friction_stops_a_sliding_block_at_the_coulomb_distance():
    # a 2x2x2 block (not connected to its clamped voxel) on the floor, launched along x at
    # v0: Coulomb friction decelerates it at mu_d g, so it stops after v0^2 / (2 mu_d g)
    m = loose_block(anchor_z=2, name="slide")
    p = PHYS.replace(settle_time=0.0, duration=0.1, floor=True, floor_height=0.0,
                     global_damping=0.0, viscosity=0.0, fluid_density=0.0, free_end=[3, 0, 0])
    backend.init("cpu", "f64")
    eng = MassSpringEngine(p, 1, m.shape)
    eng.reset(Simulator(p).prepare(m, np.zeros((1,) + m.shape)))
    v0 = 0.1
    v = eng.v.to_numpy()
    moving = eng.nodep.to_numpy()[0, :, 0] > 0
    v[0, moving, 0] = v0
    eng.v.from_numpy(v)
    x_start = 0.035                                  # centre of voxel (3, 0, 0) at rest
    eng.advance(int(0.04 / eng.dt))
    x1 = eng.free_end()[0, 0]
    eng.advance(int(0.02 / eng.dt))
    x2 = eng.free_end()[0, 0]
    assert x1 - x_start == pytest.approx(v0 ** 2 / (2 * p.dynamic_friction * p.gravity), rel=0.05)
    assert abs(x2 - x1) < 1e-6                       # and then it sticks
    assert abs(eng.free_end()[0, 2] - 0.005) < 1e-5   # resting on the floor, not sinking


def test_body_diagonal_lattice_sags_like_the_default_one():
    # same E and nu = 1/4 from a different spring split: the static sag of the clamped beam
    # must agree with the default lattice's (0.6537 mm, within 10% of Timoshenko there)
    # (settled by the ground dashpots: the static state does not depend on the damping)
    from test_physics import S_TRACE, timoshenko_deflection
    p = PHYS.replace(settle_time=0.15, duration=0.01, global_damping=0.01, material_viscosity=0.0)
    backend.init("cpu", "f64")
    eng = MassSpringEngine(p, 1, (20, 8, 8), body_diagonals=True)
    eng.reset(Simulator(p).prepare(Morphology.block(material=1), np.zeros((1, 20, 8, 8))))
    assert eng.dt < stable_dt(p, [p.youngs_modulus], [p.density])  # stiffer edges (0.53 E L): smaller step
    eng.advance(int(0.15 / eng.dt))
    sag = 0.04 - eng.free_end()[0, 2]
    assert sag == pytest.approx(sum(timoshenko_deflection(S_TRACE)), rel=0.10)


def test_recorded_steps_are_the_engines_and_forces_balance():
    # the gradient's engine (record_force, _advance_record: steps into time slots) steps
    # exactly like the plain engine; the node forces it keeps are internal (springs only), so
    # they sum to zero over the nodes (Newton's third law) while single ones are large
    import taichi as ti
    rng = np.random.default_rng(4)
    mats = np.where(rng.random((5, 3, 3)) < 0.5, 3, 1).astype(np.uint8)
    p = PHYS.replace(settle_time=0.0, duration=0.003)
    backend.init("cpu", "f64")
    batch = Simulator(p).prepare(Morphology(mats, name="r"), rng.random((1, 5, 3, 3)))
    plain = MassSpringEngine(p, 1, mats.shape)
    rec = MassSpringEngine(p, 1, mats.shape, record_force=True)
    plain.reset(batch)
    rec.reset(batch)
    steps = 120
    xs = ti.Vector.field(3, float, shape=(steps + 1, 1, rec.N))
    vs = ti.Vector.field(3, float, shape=(steps + 1, 1, rec.N))
    fs = ti.Vector.field(3, float, shape=(steps + 1, 1, rec.N))
    om = 2 * math.pi / p.actuation_period
    rec._advance_record(0, 0, steps, xs, vs, fs, rec.dt, p.settle_time, om, p.gravity,
                        (p.runaway_limit * p.voxel_size) ** 2, p.floor_height)
    for n in (1, 37, steps):
        plain.advance(n - plain.n_done)
        assert np.array_equal(xs.to_numpy()[n, 0], plain.positions()[0])
        assert np.array_equal(vs.to_numpy()[n, 0], plain.v.to_numpy()[0])
    assert np.array_equal(rec.free_end(), plain.free_end())
    f = fs.to_numpy()[:steps, 0]                            # [steps, N, 3]
    scale = np.abs(f).sum(axis=1).max()
    assert scale > 10 * PHYS.voxel_mass * PHYS.gravity
    assert np.abs(f.sum(axis=1)).max() < 1e-12 * scale


@pytest.mark.slow
@pytest.mark.parametrize("collision, floor", [("off", False), ("contact", True)])
def test_node_parallel_layout_is_the_lattice_engine_to_rounding(collision, floor):
    # the GPU layout (one thread per pair and node, a few launches per step) runs serially on
    # this CPU: the per-pair engine's sums in the same order, so the traces agree to the last
    # bits (the compiler may fuse a multiply-add differently in the two kernels)
    from taichi_softbot.engines.mass_spring import MassSpringNodeEngine

    p = PHYS.replace(settle_time=0.004, duration=0.012, self_collision=collision, floor=floor,
                     floor_height=-0.0005)
    shape = (6, 4, 4)
    morphs = [Morphology.with_shell(shape=shape, name="shell"),
              Morphology.block(shape=shape, material=3),
              Morphology.block(shape=shape, material=1)]
    ph = np.random.default_rng(3).uniform(0, 1, (3,) + shape)
    lattice = Simulator(p).run(morphs, ph)
    nodes_sim = Simulator(p, engine="mass_spring_nodes")
    nodes = nodes_sim.run(morphs, ph)
    assert isinstance(nodes_sim._engines[(3, shape)], MassSpringNodeEngine)
    assert np.array_equal(lattice.status_code, nodes.status_code)
    assert np.allclose(lattice.trace, nodes.trace, rtol=0, atol=1e-14)     # m; motion ~1e-4
    assert np.isfinite(lattice.trace).all() and np.ptp(lattice.trace[1, :, 3]) > 1e-5


@pytest.mark.parametrize("n", [2, 3])
def test_refined_lattice_keeps_the_material_law_mass_clamp_and_trace_point(n):
    # n^3 cells per voxel: the same continuum E and G = E / 2.5 under affine strains, the
    # same total mass, the clamp = every node of the x = 0 voxel slab, and the traced point
    # (mean of cell centres) = the voxel centres at rest
    p = PHYS.replace(nodes_per_edge=n)
    mats = np.ones((3, 2, 2), np.uint8)
    fixed = np.zeros(mats.shape, bool)
    fixed[0] = True
    w = np.zeros(mats.shape)
    w[-1] = 1 / 4                                               # x_face of the last layer
    lat = build_lattice(mats, np.zeros(mats.shape, bool), np.zeros(mats.shape), w, p)
    L = PHYS.voxel_size
    V = mats.size * L ** 3
    E, eps = PHYS.youngs_modulus, 1e-6
    uniaxial = np.diag([eps, -0.25 * eps, -0.25 * eps])
    assert _strain_energy(lat, uniaxial) / V == pytest.approx(0.5 * E * eps ** 2, rel=1e-4)
    shear = np.zeros((3, 3))
    shear[0, 1] = shear[1, 0] = eps / 2
    assert _strain_energy(lat, shear) / V == pytest.approx(0.5 * E / 2.5 * eps ** 2, rel=1e-4)
    assert lat.mass.sum() == pytest.approx(mats.size * PHYS.voxel_mass)
    assert lat.k.max() == pytest.approx(0.4 * E * L / n)
    clamped = build_lattice(mats, fixed, np.zeros(mats.shape), w, p)
    assert set(np.round(clamped.x0[clamped.fixed, 0] / L * n).astype(int)) == set(range(n + 1))
    assert clamped.fixed.sum() == (n + 1) * (2 * n + 1) ** 2
    np.testing.assert_allclose(lat.weight @ lat.x0, [2.5 * L, L, L], rtol=1e-12)
    # Kelvin-Voigt: every spring's dashpot is tau k, tau = eta / E
    np.testing.assert_allclose(lat.c_mat, lat.k * PHYS.material_viscosity / E, rtol=1e-12)


def test_refined_run_sags_like_the_coarse_one():
    # a 10x4x4 beam at n = 1 and n = 2 (same voxels, same clamp): the static sag of the same
    # traced point agrees to the lattice's discretisation error (a few per cent)
    m = Morphology.block(shape=(10, 4, 4), material=1)
    sag = {}
    for n in (1, 2):
        p = PHYS.replace(nodes_per_edge=n, global_damping=0.05, material_viscosity=0.0)
        res = Simulator(p.replace(settle_time=0.06, duration=0.002)).run(m, np.zeros((1, 10, 4, 4)))
        sag[n] = 0.02 - res.trace[0, -1, 3]
    assert sag[1] > 0 and sag[2] == pytest.approx(sag[1], rel=0.08)


@pytest.mark.slow
@pytest.mark.parametrize("volumetric", [False, True])
def test_material_damping_ratio_does_not_depend_on_voxel_size_or_refinement(volumetric):
    # free vibration after release under gravity (log decrement): a 10 x 4 x 4 cm cantilever
    # of 1 cm voxels at n = 1 and n = 2, and of 0.5 cm voxels (20x8x8, the two x-layers of the
    # 1 cm clamp clamped): Kelvin-Voigt dashpots per unit volume and drag per unit area give
    # the same first-mode damping ratio (KV: zeta = pi f tau, plus the water's form drag),
    # with the volumetric term too (its own Kelvin-Voigt dashpot)
    from taichi_softbot.engines.mass_spring.free_vibration import first_mode
    coarse = Morphology.block(shape=(10, 4, 4), material=1)
    fr = np.zeros((20, 8, 8), bool)
    fr[:2] = True
    fine = Morphology(np.ones((20, 8, 8), np.uint8), fixed_region=fr, name="fine")
    phys = PHYS.replace(volumetric_stiffness=volumetric)
    f1, z1, _ = first_mode(phys, coarse, duration=0.09)
    f2, z2, _ = first_mode(phys.replace(nodes_per_edge=2), coarse, duration=0.09)
    fh, zh, _ = first_mode(phys.replace(voxel_size=0.005), fine, duration=0.09)
    tau = PHYS.material_viscosity / PHYS.youngs_modulus
    assert z1 == pytest.approx(math.pi * f1 * tau, rel=0.10)    # the material's own ratio
    assert z2 == pytest.approx(z1, rel=0.05)
    assert zh == pytest.approx(z1, rel=0.05)
    assert f2 == pytest.approx(f1, rel=0.05) and fh == pytest.approx(f1, rel=0.05)
