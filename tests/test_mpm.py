"""The MLS-MPM engine (`mpm`, `mpm_fluid`): material constants, eigenstretch, Poisson's ratio,
floor friction, beam theory and the lattice, an actuated bimorph against the lattice, batch
independence and failure, the fluid's viscosity, the CLI, and the phase gradient (engines/mpm/adjoint.py)
against central differences."""
import json
import math

import numpy as np
import pytest
from scipy.optimize import curve_fit

from taichi_softbot import Morphology, Simulator, backend, load_preset
from taichi_softbot.engines import ENGINES
from taichi_softbot.engines.base import OK, RUNAWAY, BatchInput, sample_times
from taichi_softbot.engines.mpm import MPMEngine, MPMFluidEngine, lame
from taichi_softbot.errors import SimulationError


def engine(p, batch_size, canvas, **opts):
    backend.init("cpu", p.precision)
    return MPMEngine(p, batch_size, canvas, **opts)


def batch_of(mats, fixed=None, phases=None, free_end=None):
    """A BatchInput by hand (allows a free-floating body, which Simulator.prepare refuses)."""
    mats = np.asarray(mats, dtype=np.uint8)
    if fixed is None:
        fixed = np.zeros(mats.shape, bool)
        fixed[:, 0] = True
    if phases is None:
        phases = np.zeros(mats.shape)
    if free_end is None:
        free_end = np.zeros(mats.shape)
        face = mats[:, -1] != 0
        free_end[:, -1] = face / face.sum(axis=(1, 2))[:, None, None]
    return BatchInput(mats, fixed & (mats != 0), phases, free_end)


def timoshenko(a, l, E, nu, rho, g, h, b):
    """Deflection at a of a cantilever of free length l under its own weight (bending + shear),
    Cowper's shear coefficient of a rectangle; and the Rayleigh frequency of that shape (Hz)."""
    A, I = b * h, b * h ** 3 / 12
    G = E / (2 * (1 + nu))
    kappa = 10 * (1 + nu) / (12 + 11 * nu)
    w = rho * g * A
    y = lambda x: (w * x ** 2 * (6 * l ** 2 - 4 * l * x + x ** 2) / (24 * E * I)  # noqa: E731
                   + w * (l * x - x ** 2 / 2) / (kappa * G * A))
    xs = np.linspace(0, l, 2001)
    ys = y(xs)
    omega2 = g * np.trapezoid(ys, xs) / np.trapezoid(ys ** 2, xs)
    return y(a), math.sqrt(omega2) / (2 * math.pi)


def fit_ringing(trace, t_min=0.01):
    """Static level and undamped frequency (Hz) of a damped ringing z(t) = zs + A e^-st cos(wt+p)."""
    t, z = trace[:, 0], trace[:, 3]
    sel = t > t_min
    f = lambda t, zs, A, s, w, ph: zs + A * np.exp(-s * t) * np.cos(w * t + ph)  # noqa: E731
    p0 = [z[sel][-10:].mean(), z[0] - z[sel][-10:].mean(), 20.0, 2 * np.pi * 23, 0.0]
    (zs, A, s, w, ph), _ = curve_fit(f, t[sel], z[sel], p0=p0, maxfev=20000)
    return zs, math.sqrt(w * w + s * s) / (2 * math.pi)


def test_registered_and_options_checked():
    assert ENGINES.get("mpm") is MPMEngine and ENGINES.get("mpm_fluid") is MPMFluidEngine
    p = load_preset("physical")
    with pytest.raises(SimulationError, match="unknown option"):
        engine(p, 1, (2, 1, 1), colour=1)
    with pytest.raises(SimulationError, match="viscosity"):
        engine(p.replace(viscosity=0.0), 1, (2, 1, 1), fluid=True)


def test_material_constants_are_the_presets():
    # Lame constants reproduce E and nu, and the particles carry them (nu = 0.35, not 0.25)
    E, nu = 5.0e6, 0.35
    mu, lam = lame(E, nu)
    assert mu * (3 * lam + 2 * mu) / (lam + mu) == pytest.approx(E, rel=1e-12)
    assert lam / (2 * (lam + mu)) == pytest.approx(nu, rel=1e-12)
    p = load_preset("physical")
    eng = engine(p, 1, (2, 2, 1))
    dt = eng.reset(batch_of(np.ones((1, 2, 2, 1))))
    n = eng.particle_counts()[0]
    assert n == 4 * 8
    mat = eng.pmat.to_numpy()[0, :n]
    assert np.allclose(mat[:, 0], mu) and np.allclose(mat[:, 1], lam)
    assert eng.pm.to_numpy()[0, :n].sum() == pytest.approx(4 * p.density * p.voxel_size ** 3)
    # time step: cfl dx / p-wave speed, dx = L (8 particles per grid cell)
    from taichi_softbot.engines.mpm import DEFAULT_OPTIONS
    assert eng.dx == p.voxel_size / DEFAULT_OPTIONS["grid_per_voxel"] == p.voxel_size
    assert dt == pytest.approx(DEFAULT_OPTIONS["cfl"] * eng.dx / math.sqrt((lam + 2 * mu) / p.density))
    # clamped nodes: the closed box of the x = 0 voxels (0 <= x <= L, 0 <= y <= 2L,
    # 0 <= z <= L), grown by one node across the faces on empty space: -x, -y, +y, -z, +z
    # (not +x, where the free voxels continue): 3 x 5 x 4 nodes from x = -L, y = -L, z = -L
    fix = eng.gfix.to_numpy()[0].astype(bool)
    lo = eng.grid_lo
    assert fix.sum() == 3 * 5 * 4
    assert fix[lo[0] - 1:lo[0] + 2, lo[1] - 1:lo[1] + 4, lo[2] - 1:lo[2] + 3].all()
    # the same rule with dx = L / 2: 4 x 7 x 5 nodes
    eng2 = engine(p, 1, (2, 2, 1), grid_per_voxel=2)
    eng2.reset(batch_of(np.ones((1, 2, 2, 1))))
    fix2 = eng2.gfix.to_numpy()[0].astype(bool)
    lo2 = [2 * v for v in eng2.grid_lo]
    assert fix2.sum() == 4 * 7 * 5
    assert fix2[lo2[0] - 1:lo2[0] + 3, lo2[1] - 1:lo2[1] + 6, lo2[2] - 1:lo2[2] + 4].all()


@pytest.mark.slow
def test_free_block_follows_the_eigenstretch():
    # an unclamped all-active block, no gravity, slow drive: stress-free swelling, each edge
    # scales by s(t) = 1 + a sin(2 pi t / T) exactly (quasi-static)
    p = load_preset("physical").replace(settle_time=0.0, gravity=0.0, global_damping=0.05,
                                        actuation_period=0.02)
    mats = np.full((1, 3, 3, 3), 3)
    eng = engine(p, 1, (3, 3, 3), margin=3)
    dt = eng.reset(batch_of(mats, fixed=np.zeros(mats.shape, bool)))
    n = eng.particle_counts()[0]
    x0 = eng.positions()[0, :n]
    span0 = np.ptp(x0, axis=0)
    for frac in (0.25, 0.75):            # largest swelling and largest shrinking
        eng.advance(int(round(frac * p.actuation_period / dt)) - eng.n_done)
        s = 1 + p.actuation_amplitude * math.sin(2 * math.pi * eng.n_done * dt / p.actuation_period)
        span = np.ptp(eng.positions()[0, :n], axis=0)
        assert np.allclose(span / span0, s, rtol=2e-3), (span / span0, s)


@pytest.mark.slow
def test_block_on_a_frictionless_floor_contracts_by_its_poisson_ratio(monkeypatch):
    # a free 4x4x4 block standing on a frictionless floor (a roller support) under its own
    # weight is in uniaxial stress sigma_zz = -rho g (h - z), sigma_xx = sigma_yy = 0 (exact
    # elasticity): mean strains e_zz = -rho g h / (2 E) and e_xx = e_yy = -nu e_zz. The mean
    # strains are the least-squares affine fit of the particle displacements (its slope of a
    # quadratic profile is the mean derivative). Three pairs of one batch, materials with
    # nu = 0.25, 0.35, 0.45; heavy ground damping settles them in ~0.05 s; a static body must
    # carry its weight and no more (drag acts on velocity only)
    from taichi_softbot import materials
    nus = (0.25, 0.35, 0.45)
    for i, nu in enumerate(nus):
        monkeypatch.setitem(materials.MATERIALS, 200 + i,
                            materials.Material(200 + i, f"nu{nu}", poisson_ratio=nu))
    E, n = 1.0e5, 4
    p = load_preset("physical").replace(settle_time=0.0, youngs_modulus=E, floor=True,
                                        floor_height=0.0, static_friction=0.0,
                                        dynamic_friction=0.0, global_damping=0.4,
                                        viscosity=0.0)
    mats = np.stack([np.full((n, n, n), 200 + i) for i in range(3)])
    eng = engine(p, 3, (n, n, n), margin=2)
    dt = eng.reset(batch_of(mats, fixed=np.zeros(mats.shape, bool)))
    k = eng.particle_counts()[0]
    X0 = eng.positions()[:, :k]
    eng.advance(round(0.06 / dt))
    X = eng.positions()[:, :k]
    for b, nu in enumerate(nus):
        fit, *_ = np.linalg.lstsq(np.c_[X0[b], np.ones(k)], X[b], rcond=None)
        F = fit[:3].T                              # mean deformation gradient
        e_zz = F[2, 2] - 1
        e_lat = 0.5 * (F[0, 0] + F[1, 1]) - 1
        assert -e_lat / e_zz == pytest.approx(nu, rel=0.02), (nu, -e_lat / e_zz)
        assert e_zz == pytest.approx(-p.density * p.gravity * n * p.voxel_size / (2 * E),
                                     rel=0.06)
        assert abs(F[0, 1]) < 1e-3 * abs(e_zz) and abs(F[0, 0] - F[1, 1]) < 1e-3 * abs(e_zz)


@pytest.mark.slow
def test_floor_friction_stops_a_sliding_block_at_the_coulomb_distance():
    # two free 2x2x2 blocks on the floor launched along x at v0 = 0.1 and 0.05 m/s: Coulomb
    # friction (dynamic_friction 0.5) decelerates each at mu_d g, so it stops after
    # v0^2 / (2 mu_d g) (1.019 and 0.255 mm) and then sticks (static friction), on the floor
    p = load_preset("physical").replace(settle_time=0.0, floor=True, floor_height=0.0,
                                        global_damping=0.0, viscosity=0.0)
    mats = np.ones((2, 2, 2, 2))
    eng = engine(p, 2, (2, 2, 2), margin=2)
    dt = eng.reset(batch_of(mats, fixed=np.zeros(mats.shape, bool),
                            free_end=np.full(mats.shape, 1 / 8)))
    k = eng.particle_counts()[0]
    v0 = np.array([0.1, 0.05])
    v = eng.v.to_numpy()
    v[:, 0, :k, 0] = v0[:, None]
    eng.v.from_numpy(v)
    x_start = eng.free_end()
    eng.advance(round(0.03 / dt))          # stops at v0 / (mu_d g) = 0.020 s at the latest
    x1 = eng.free_end()
    eng.advance(round(0.02 / dt))
    x2 = eng.free_end()
    d_th = v0 ** 2 / (2 * p.dynamic_friction * p.gravity)
    np.testing.assert_allclose(x1[:, 0] - x_start[:, 0], d_th, rtol=0.02)
    assert np.abs(x2[:, 0] - x1[:, 0]).max() < 1e-6              # and then it sticks
    assert np.abs(x2[:, 2] - x_start[:, 2]).max() < 1e-5         # resting on, not in, the floor


@pytest.mark.slow
def test_clamped_beam_sag_and_first_mode_vs_theory_and_lattice():
    # 20x8x8 passive beam, 1 cm voxels, E 5e6, rho 1000, gravity; x = 0 slab clamped, free
    # length 0.19 m; gravity switched on at t = 0 and the ringing fitted: static level = sag,
    # frequency = first bending mode. Light damping so that it rings.
    p = load_preset("physical").replace(settle_time=0.0, duration=0.1, global_damping=0.003,
                                        sample_interval=0.0005)
    m = Morphology.block(material=1)
    ph = np.zeros((1,) + m.shape)
    z0 = 0.04
    res = Simulator(p, engine="mpm").run([m], ph)
    lat = Simulator(p, engine="mass_spring").run([m], ph)
    assert res.status == ["ok"]
    zs, f = fit_ringing(res.trace[0])
    zl, fl = fit_ringing(lat.trace[0])
    sag, sag_lat = z0 - zs, z0 - zl
    # the trace is the x = 19 voxels' centre, 0.185 m from the clamp plane x = L
    sag_th, f_th = timoshenko(0.185, 0.19, p.youngs_modulus, p.poisson_ratio, p.density,
                              p.gravity, 0.08, 0.08)
    assert sag == pytest.approx(sag_th, rel=0.10), (sag, sag_th)
    assert sag == pytest.approx(sag_lat, rel=0.10), (sag, sag_lat)
    assert f == pytest.approx(f_th, rel=0.10), (f, f_th)
    assert f == pytest.approx(fl, rel=0.10), (f, fl)


@pytest.mark.slow
def test_actuated_bimorph_bends_like_the_lattice():
    # the 20x8x8 passive shell with the lower half of its core active (18x6x3), physical
    # preset, uniform phase, one 4 Hz cycle after a 0.05 s settle: the free end's peak-to-peak
    # z agrees with the lattice's within 15% (measured +6.7% at nu 0.35, +2.8% at the
    # lattice's own nu 0.25; docs/engine-mpm.md)
    p = load_preset("physical").replace(settle_time=0.05, duration=0.25)
    core = np.full((18, 6, 6), 1, np.uint8)
    core[:, :, :3] = 3
    m = Morphology.with_shell(core, name="bimorph")
    ph = np.zeros((1,) + m.shape)
    res = Simulator(p, engine="mpm").run([m], ph)
    lat = Simulator(p, engine="mass_spring").run([m], ph)
    assert res.status == ["ok"] and lat.status == ["ok"]
    p2p, p2p_lat = np.ptp(res.trace[0, :, 3]), np.ptp(lat.trace[0, :, 3])
    assert p2p_lat > 0.03                        # a real bend: the lattice's tip moves 41 mm
    assert p2p == pytest.approx(p2p_lat, rel=0.15), (p2p, p2p_lat)


@pytest.mark.slow
def test_pairs_independent_and_a_failing_pair_isolated():
    # three pairs of one batch: two clamped beams (different drives) and one free body that
    # falls past runaway_limit; pair 0's trace is the same next to other pairs (run 2)
    p = load_preset("physical").replace(settle_time=0.0, duration=0.05, runaway_limit=0.5,
                                        actuation_period=0.04, youngs_modulus=5e5,
                                        actuation_amplitude=0.05, global_damping=0.0)
    mats = np.full((3, 5, 2, 2), 3)
    fixed = np.zeros(mats.shape, bool)
    fixed[:2, 0] = True
    phases = np.zeros(mats.shape)
    phases[1] = 0.25
    eng = engine(p, 3, (5, 2, 2), margin=3)
    raw = eng.run(batch_of(mats, fixed=fixed, phases=phases))
    assert list(raw.status) == [OK, OK, RUNAWAY]
    assert np.isnan(raw.trace[2, -1, 1:]).all() and np.isfinite(raw.fail_time[2])
    assert np.isfinite(raw.trace[:2]).all()
    # drive on: the two clamped pairs differ, and they move
    assert np.ptp(raw.trace[0, :, 1]) > 1e-4
    assert not np.allclose(raw.trace[0], raw.trace[1])
    # pair 0 again, now next to a passive beam and a third phase: bit-identical trace
    mats2, phases2, fixed2 = mats.copy(), phases.copy(), fixed.copy()
    mats2[1], phases2[2], fixed2[2, 0] = 1, 0.5, True
    raw2 = eng.run(batch_of(mats2, fixed=fixed2, phases=phases2))
    assert list(raw2.status) == [OK, OK, OK]
    assert np.array_equal(raw2.trace[0], raw.trace[0])


@pytest.mark.slow
def test_fluid_viscosity_monotonically_damps_bending():
    # an 8x2x2 bimorph (lower layer active) in a tank of viscous fluid; higher viscosity, smaller
    # tip stroke. Soft (E 1e5) and fast (10 Hz) so that one cycle is ~900 steps.
    p = load_preset("physical").replace(settle_time=0.0, gravity=0.0, youngs_modulus=1.0e5,
                                        actuation_period=0.1, duration=0.1,
                                        sample_interval=0.002, global_damping=0.0,
                                        viscosity=30.0)
    mats = np.ones((1, 8, 2, 2), np.uint8)
    mats[:, 1:, :, 0] = 3
    batch = batch_of(mats)
    backend.init("cpu", p.precision)
    eng = MPMFluidEngine(p, 1, (8, 2, 2))
    strokes = []
    for mu_f in (0.3, 3.0, 30.0):
        # dt is set by the largest viscosity (the preset's); the sweep changes only mu_f
        eng.reset(batch)
        eng.set_fluid_viscosity(mu_f)
        steps, samples = sample_times(eng.dt, p.total_time, p.sample_interval)
        z = []
        for n in samples:
            eng.advance(n - eng.n_done)
            z.append(eng.free_end()[0, 2])
        assert eng.status.to_numpy()[0] == OK
        strokes.append(np.ptp(z))
    assert strokes[0] > strokes[1] > strokes[2] > 0, strokes
    assert strokes[2] < 0.8 * strokes[0]


@pytest.mark.slow
def test_cli_simulate_with_the_mpm_engine(capsys):
    from taichi_softbot.cli import main

    rc = main(["simulate", "--morphology", "catheter_2", "--preset", "physical", "--engine",
               "mpm", "--phase", "0", "--set", "settle_time=0.0", "--set", "duration=0.004",
               "--set", "sample_interval=0.002", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["engine"] == "mpm" and out["status"] == "ok"
    assert len(out["trace"]) >= 2 and np.isfinite(out["fitness"])


@pytest.mark.slow
def test_phase_gradient_matches_central_differences_and_segments(tmp_path, capsys):
    # `gradcheck --engine mpm` on a 4x2x2 half-active block, 20 steps of the physical preset
    # (float64): the autodiff gradient (MPMAdjoint, 5-step checkpointed segments by default)
    # within 1e-4 of central differences of the forward engine along random directions and
    # single voxels; the same gradient from one 20-step segment (no recomputation) agrees, and
    # the fitness is the Simulator's
    from taichi_softbot import grad
    from taichi_softbot.cli import main
    from taichi_softbot.formats import write_morphology
    from taichi_softbot.grad_check import preset_with_steps
    from taichi_softbot.engines.mpm import MPMAdjoint as MPMGradient

    mat = np.where(np.random.default_rng(7).random((4, 2, 2)) < 0.5, 3, 1).astype(np.uint8)
    m = Morphology(mat, name="tiny-4x2x2")
    path = tmp_path / "tiny.json"
    write_morphology(m, path)
    rc = main(["gradcheck", "--morphology", str(path), "--preset", "physical", "--engine", "mpm",
               "--steps", "20", "--directions", "2", "--voxels", "2", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and out["engine"] == "mpm" and out["precision"] == "f64"
    assert out["smooth_checks"] >= 3 and out["max_rel_error"] <= 1e-4, out
    assert max(abs(r["autodiff"]) for r in out["checks"]) > 1e-5       # not a zero gradient
    p = preset_with_steps(load_preset("physical"), 20, "mpm")
    ph = np.random.default_rng(3).random((1,) + m.shape)
    f5, g5, runner = grad.value_and_grad(p, m, ph, return_runner=True)
    assert isinstance(runner, MPMGradient) and (runner.K, runner.n_seg) == (5, 4)
    f20, g20, runner20 = grad.value_and_grad(p, m, ph, segment=20, return_runner=True)
    assert runner20.n_seg == 1
    np.testing.assert_allclose(g5, g20, rtol=1e-10, atol=1e-14)
    assert f5[0] == f20[0]
    assert np.all(g5[0][~m.active] == 0) and np.abs(g5[0][m.active]).max() > 1e-5
    np.testing.assert_allclose(f5, grad.fitness(p, m, ph), rtol=1e-12)
