"""The MLS-MPM engine (`mpm`, `mpm_fluid`): material constants, eigenstretch, beam theory and the
lattice, batch independence and failure, the fluid's viscosity, the CLI. (The ti.ad.Tape check
compiles for minutes: it is `python benchmarks/bench_mpm.py --tape`.)"""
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
    # time step: cfl dx / p-wave speed
    from taichi_softbot.engines.mpm import DEFAULT_OPTIONS
    assert dt == pytest.approx(DEFAULT_OPTIONS["cfl"] * p.voxel_size / 2 / math.sqrt((lam + 2 * mu) / p.density))
    # clamped nodes: the closed box of the x = 0 voxels, x <= L, 0 <= y <= 2L, 0 <= z <= L
    fix = eng.gfix.to_numpy()[0].astype(bool)
    lo = eng.grid_lo
    r = 2
    assert fix.sum() == 3 * 5 * 3
    assert fix[r * lo[0]:r * lo[0] + 3, r * lo[1]:r * lo[1] + 5, r * lo[2]:r * lo[2] + 3].all()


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


def test_cli_simulate_with_the_mpm_engine(capsys):
    from taichi_softbot.cli import main

    rc = main(["simulate", "--morphology", "catheter_2", "--preset", "physical", "--engine",
               "mpm", "--phase", "0", "--set", "settle_time=0.0", "--set", "duration=0.004",
               "--set", "sample_interval=0.002", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["engine"] == "mpm" and out["status"] == "ok"
    assert len(out["trace"]) >= 2 and np.isfinite(out["fitness"])
