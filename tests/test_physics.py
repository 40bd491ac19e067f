"""Physics of the mass-spring lattice (physical preset) against beam theory, symmetry and energy.

The beam is the 20x8x8 passive block of 1 cm voxels (E 5e6 Pa, density 1000 kg/m^3) with its
x=0 slab clamped: both node planes x=0 and x=1 are fixed, so the free length is 19 voxels
(0.19 m) and the section 8 x 8 voxels (0.08 m square). Durations are shortened with
preset.replace(duration=..., settle_time=...) to keep the tests quick (~10 s in all).
"""
import numpy as np
import pytest

from taichi_softbot import Morphology, Simulator, backend, load_preset
from taichi_softbot.engines.mass_spring import MassSpringEngine

E, RHO, G_ACC, L = 5.0e6, 1000.0, 9.81, 0.01
SIDE = 0.08          # m, square section
ELL = 0.19           # m, free length (x = 0.01 .. 0.20)
NU = 0.25            # the central-force lattice's Poisson ratio
S_TRACE = 0.185      # m from the clamp: the x=19 voxel centres the x_face trace follows


def timoshenko_deflection(s):
    """Deflection at distance s from the clamp of a cantilever under its own weight, bending
    (Euler-Bernoulli) plus shear (Timoshenko, shear coefficient of a square section)."""
    A, I = SIDE ** 2, SIDE ** 4 / 12
    G = E / (2 * (1 + NU))
    kappa = 10 * (1 + NU) / (12 + 11 * NU)   # Cowper's coefficient, rectangular section
    w = RHO * G_ACC * A                      # N/m, distributed own weight
    bend = w * s ** 2 * (6 * ELL ** 2 - 4 * ELL * s + s ** 2) / (24 * E * I)
    shear = w * (ELL * s - s ** 2 / 2) / (kappa * G * A)
    return bend, shear


def first_mode_hz():
    """Rayleigh's estimate of the first bending mode with the static Timoshenko deflection as
    the trial shape: w^2 = g int(y) / int(y^2) (uniform mass); within 0.5% of the exact
    Euler-Bernoulli value when shear is dropped, checked below."""
    s = np.linspace(0.0, ELL, 4001)
    b, sh = timoshenko_deflection(s)
    y = b + sh
    return np.sqrt(G_ACC * np.trapezoid(y, s) / np.trapezoid(y * y, s)) / (2 * np.pi), b


def beam():
    return Morphology.block(material=1, name="beam")


def test_rayleigh_reference_matches_euler_bernoulli():
    _, yb = first_mode_hz()
    s = np.linspace(0.0, ELL, 4001)
    f_rayleigh_eb = np.sqrt(G_ACC * np.trapezoid(yb, s) / np.trapezoid(yb * yb, s)) / (2 * np.pi)
    EI, mass_per_length = E * SIDE ** 4 / 12, RHO * SIDE ** 2
    f_exact_eb = 1.8751 ** 2 / (2 * np.pi) * np.sqrt(EI / (mass_per_length * ELL ** 4))
    assert f_rayleigh_eb == pytest.approx(f_exact_eb, rel=0.005)


def test_static_tip_sag_matches_timoshenko():
    # drive off (all passive); the static sag does not depend on the damping, so the beam is
    # settled by Voxelyze's ground dashpots (the 24 Hz mode damped ~50%: static after 0.15 s;
    # the preset's own material damping, 5% of critical, would need ~1 s)
    p = load_preset("physical").replace(settle_time=0.15, duration=0.01, sample_interval=0.005,
                                        global_damping=0.01, material_viscosity=0.0)
    res = Simulator(p).run(beam(), np.zeros((1, 20, 8, 8)))
    assert res.ok.all()
    z = res.trace[0, :, 3]
    assert abs(z[-1] - z[0]) < 1e-3 * abs(z[0] - 0.04)      # static: no drift left
    sag = 0.04 - z[-1]                                      # the undeformed centre is at 4 cm
    bend, shear = timoshenko_deflection(S_TRACE)
    assert 0.10 < shear / bend < 0.25                       # shear matters at this aspect
    assert sag == pytest.approx(bend + shear, rel=0.10)
    # and it is not the pure-bending value by accident
    assert abs(sag - bend) > 0.02 * bend


@pytest.mark.slow
def test_first_bending_mode_frequency():
    # gravity switched on at t = 0 from the straight beam: free vibration about the sag;
    # the preset's material damping (5% of critical at this mode) lets it ring
    p = load_preset("physical").replace(settle_time=0.0, duration=0.2, sample_interval=2e-4,
                                        global_damping=0.0)
    res = Simulator(p).run(beam(), np.zeros((1, 20, 8, 8)))
    t, z = res.trace[0, :, 0], res.trace[0, :, 3]
    zz = z - z.mean()
    i = np.flatnonzero(np.diff(np.sign(zz)) != 0)
    tc = t[i] - zz[i] * (t[i + 1] - t[i]) / (zz[i + 1] - zz[i])   # interpolated crossings
    assert len(tc) >= 7
    f = (len(tc) - 1) / (2 * (tc[-1] - tc[0]))
    f_theory, _ = first_mode_hz()
    assert 20 < f_theory < 25
    assert f == pytest.approx(f_theory, rel=0.10)
    # FFT peak agrees with the crossings
    spec = np.abs(np.fft.rfft(zz * np.hanning(len(zz))))
    freqs = np.fft.rfftfreq(len(zz), d=t[1] - t[0])
    assert abs(freqs[np.argmax(spec[1:]) + 1] - f) < 1.5 / (t[-1] - t[0])


def _engine(p, batch_size):
    backend.init("cpu", p.precision)
    return MassSpringEngine(p, batch_size, (20, 8, 8))


def test_y_symmetric_morphology_and_phases_stay_symmetric(rng):
    core = rng.choice([0, 1, 3], size=(18, 6, 6), p=[0.2, 0.3, 0.5]).astype(np.uint8)
    core = np.concatenate([core[:, :3], core[:, :3][:, ::-1]], axis=1)    # mirror in y
    m = Morphology.with_shell(core, name="ysym")
    ph = rng.uniform(0, 1, (20, 8, 8))
    ph = np.concatenate([ph[:, :4], ph[:, :4][:, ::-1]], axis=1)
    p = load_preset("physical").replace(settle_time=0.005, duration=0.03)
    eng = _engine(p, 1)
    eng.reset(Simulator(p).prepare(m, ph))
    eng.advance(int(0.03 / eng.dt))
    # voxel centres (the mean of each voxel's own corner nodes): with face joins a mirrored
    # morphology's node copies at a split point are numbered in a mirrored order, its voxels
    # are not
    vox = np.argwhere(m.filled)
    c = eng.voxel_centres([vox], len(vox))[0]
    disp = np.abs(c - (vox + 0.5) * p.voxel_size).max()
    assert disp > 1e-3                                  # it did move (drive + gravity)
    row = {tuple(v): r for r, v in enumerate(vox)}
    mirror = c[[row[(i, 7 - j, k)] for i, j, k in vox]].copy()
    mirror[:, 1] = SIDE - mirror[:, 1]
    assert np.abs(c - mirror).max() < 1e-10 * disp + 1e-15


@pytest.mark.parametrize("volumetric", [False, True])
def test_total_energy_never_increases_with_damping_and_no_drive(volumetric):
    # (with the volumetric term its own Kelvin-Voigt dashpot must dissipate too)
    p = load_preset("physical").replace(settle_time=0.0, duration=0.05,
                                        volumetric_stiffness=volumetric)
    eng = _engine(p, 1)
    eng.reset(Simulator(p).prepare(beam(), np.zeros((1, 20, 8, 8))))
    tot = []
    for _ in range(int(0.0095 / eng.dt)):          # 9.5 ms (1,500 steps without the term)
        eng.advance(1)
        tot.append(eng.energy()[0].sum())
    d = np.diff(tot)
    assert d.max() <= 1e-13 * abs(tot[0])
    assert tot[-1] < tot[0] - 1e-4                      # and it really dissipates


@pytest.mark.parametrize("volumetric", [False, True])
def test_energy_conserved_without_damping(volumetric):
    # checks the energy bookkeeping itself: without dashpots the symplectic integrator keeps the
    # total within a small fraction of the energy exchanged (kinetic peak); with the volumetric
    # term this also checks that its forces are the gradient of its energy
    p = load_preset("physical").replace(settle_time=0.0, duration=0.05, bond_damping=0.0,
                                        global_damping=0.0, viscosity=0.0, fluid_density=0.0,
                                        material_viscosity=0.0, volumetric_stiffness=volumetric)
    eng = _engine(p, 1)
    eng.reset(Simulator(p).prepare(beam(), np.zeros((1, 20, 8, 8))))
    en = []
    for _ in range(1500):
        eng.advance(1)
        en.append(eng.energy()[0])
    en = np.array(en)
    tot = en.sum(1)
    assert en[:, 0].max() > 1e-4
    assert np.ptp(tot) < 0.005 * en[:, 0].max()     # measured 0.17%


@pytest.mark.slow
def test_identical_pairs_identical_and_batch_independent(rng):
    p = load_preset("physical").replace(settle_time=0.005, duration=0.01)
    sim = Simulator(p)
    core = rng.choice([0, 1, 3], size=(18, 6, 6)).astype(np.uint8)
    m = Morphology.with_shell(core, name="r")
    ph = rng.uniform(0, 1, (20, 8, 8))
    alone = sim.run(m, ph[None])
    same = sim.run([m] * 3, np.repeat(ph[None], 3, axis=0))
    assert np.array_equal(same.trace[0], same.trace[1])
    assert np.array_equal(same.trace[0], same.trace[2])
    others = [Morphology.block(material=3), m, Morphology.with_shell(name="full")]
    ph_mix = np.stack([rng.uniform(0, 1, (20, 8, 8)), ph, rng.uniform(0, 1, (20, 8, 8))])
    mixed = sim.run(others, ph_mix)
    assert np.array_equal(mixed.trace[1], alone.trace[0])
    assert np.array_equal(same.trace[0], alone.trace[0])
    assert not np.array_equal(mixed.trace[0], mixed.trace[1])
