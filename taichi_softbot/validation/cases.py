"""Reference cases: the FE model's and the engines' gravity sag, actuated tip and first mode of
the same morphologies, in SI units (m, Hz).

Quantities (free end = the preset's `free_end` weights over voxels, each voxel's point being the
mean of its 8 corners as in the engines' trace):
- `sag_z`: z displacement of the free end under gravity, static;
- `actuated_tip`: the free end's static displacement with every active voxel at peak expansion
  (isotropic linear strain = the actuation amplitude), gravity off; its largest component;
- `mode1_hz`: the natural frequency of the mode a z load excites most (gravity switched on),
  i.e. the first z-bending mode.
"""
from __future__ import annotations

import math
import resource
import time

import numpy as np

from ..library import load_set, set_members
from ..materials import ACTIVE, PASSIVE
from ..morphology import Morphology
from ..preset import Preset
from ..simulator import Simulator, free_end_weights

QUANTITIES = ("sag_z", "actuated_tip", "mode1_hz")
AXES = "xyz"
# the engines' linear response is measured at this fraction of the actuation amplitude and
# scaled back up (at full amplitude the lattice is in large rotation; the FE model is linear)
LINEAR_FRACTION = 0.01
# ground damping ratio per voxel for the static settles: the first mode (~20-23 Hz) at ~1.1 of
# critical (rate 2 zeta sqrt(E / rho) / L = 2 x 0.02 x 7071 1/s against 2 omega_1 ~ 270 1/s)
SETTLE_DAMPING = 0.02


def reference_morphologies(quick: bool = False) -> dict[str, Morphology]:
    """The validation set, by member name: the authors' three SAMs (catheter_1..3), a solid 20x8x8 passive block, the block
    with its lower half (z < 4) active, and the first two members of each SAM group."""
    out = {}
    authors = dict(zip(set_members("authors"), load_set("authors")))
    for k in (["catheter_2"] if quick else list(authors)):
        out[k] = authors[k]
    out["block"] = Morphology.block(material=PASSIVE, name="block")
    mats = np.full((20, 8, 8), PASSIVE, np.uint8)
    mats[:, :, :4] = ACTIVE
    out["block_bottom_active"] = Morphology(mats, name="block_bottom_active")
    if not quick:
        for group in ("nf", "nw"):
            for k, m in list(zip(set_members(group), load_set(group)))[:2]:
                out[k] = m
    return out


def fem_quantities(morph: Morphology, preset: Preset, n: int, element: str = "hexs2",
                   modes: int = 6, joins: str = "face") -> dict:
    """The FE reference quantities of one morphology at refinement n (elements per voxel
    edge): sag_z (m), actuated_tip (m, the 3-vector), mode1_hz and the lowest mode (Hz);
    voxels joined across faces only (`joins`, see validation/mesh.py)."""
    from .fem import build_model

    t0 = time.perf_counter()
    model = build_model(morph, preset, n, element, joins=joins)
    if n > 1:
        # two-grid CG on the n = 1 model (nested: L / n cells subdivide L cells); the fine
        # factorisation would not fit
        model.use_coarse(build_model(morph, preset, 1, element, joins=joins))
    w = free_end_weights(morph, preset.free_end)
    out = {"n": n, "element": element, "joins": joins, "dofs": int(len(model.free)),
           "split_corners": int(model.vmesh.split_vertices)}
    g = preset.gravity if preset.gravity > 0 else 9.81
    out["sag_z"] = float(model.corner_mean(model.solve(model.gravity_load(g)), w)[2]) \
        * preset.gravity / g
    if morph.n_active:
        tip = model.corner_mean(model.solve(model.eigenstrain_load(preset.actuation_amplitude)), w)
        out["actuated_tip"] = [float(v) for v in tip]
    f, shapes = model.modes(modes)
    part = model.z_participation(shapes)
    k = int(np.argmax(part))
    out.update(mode1_hz=float(f[k]), mode1_z_mass=float(part[k]), lowest_hz=float(f[0]),
               seconds=time.perf_counter() - t0,
               max_rss_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6)
    if model.coarse is not None:
        out["mode1_residual"] = float(model.twogrid().mode_residual[k])
        out["cg_iterations"] = list(model.twogrid().iterations)
    return out


def rest_point(morph: Morphology, spec) -> np.ndarray:
    """Rest position (m per voxel edge) of the free end: the weighted mean voxel centre."""
    w = free_end_weights(morph, spec)
    idx = np.stack(np.nonzero(w), axis=1)
    return (w[tuple(idx.T)][:, None] * (idx + 0.5)).sum(axis=0)


def fit_ringing(t: np.ndarray, z: np.ndarray) -> tuple[float, float, float]:
    """Static level, undamped natural frequency (Hz) and damping ratio of a damped free
    vibration z(t) = zs + A exp(-s t) cos(w t + p), least squares."""
    from scipy.optimize import curve_fit

    def f(t, zs, A, s, w, p):
        return zs + A * np.exp(-s * t) * np.cos(w * t + p)

    zs0 = z[-len(z) // 5:].mean()
    # starting frequency from the zero crossings about the late mean
    sgn = np.signbit(z - zs0)
    cross = np.flatnonzero(sgn[1:] != sgn[:-1])
    w0 = math.pi / np.median(np.diff(t[cross])) if len(cross) > 2 else 2 * math.pi * 20
    p0 = [zs0, z[0] - zs0, 0.1 * w0, w0, 0.0]
    (zs, A, s, w, p), _ = curve_fit(f, t, z, p0=p0, maxfev=20000)
    wn = math.hypot(w, s)
    return float(zs), wn / (2 * math.pi), float(abs(s) / wn)


def _run(preset: Preset, engine: str | None, morphs: list[Morphology], phase: float):
    sim = Simulator(preset, engine=engine)
    ph = np.full((len(morphs),) + morphs[0].shape, phase)
    t0 = time.perf_counter()
    res = sim.run(morphs, ph)
    return res, time.perf_counter() - t0


def project_quantities(morphs: dict[str, Morphology], preset: Preset, engine: str | None = None,
                       quantities=QUANTITIES) -> tuple[dict, dict]:
    """The engines' values of the quantities through the public Simulator, one batch per
    quantity: per morphology name a dict, and the runs' cost (steps, dt, wall seconds).

    Static values do not depend on the damping, so sag_z and actuated_tip settle under a
    ground dashpot near critical for the first mode (SETTLE_DAMPING) with the material
    dashpots and the fluid off (their time-step limit would only make the run longer):
    sag_z: gravity on from rest, drive off, last sample;
    mode1_hz: gravity switched on at rest with light ground damping, no material dashpots
    and no fluid drag, a damped-oscillation fit of the free end's z (undamped frequency);
    actuated_tip: gravity off, every active voxel held at peak expansion (phase 0.25 and a
    1000 s period: the drive steps to its peak at t = 0 and stays there) at LINEAR_FRACTION
    of the amplitude, the settled displacement scaled back to the full amplitude.
    """
    names = list(morphs)
    ms = [morphs[k] for k in names]
    base = preset.replace(settle_time=0.0, material_viscosity=0.0, viscosity=0.0,
                          fluid_density=0.0)
    # ground dashpot 2 zeta sqrt(m E l) per cell of edge l = L / n: rate 2 zeta sqrt(E / rho) / l,
    # so zeta / n keeps the first mode's damping near critical at every refinement
    settle = base.replace(global_damping=SETTLE_DAMPING / int(preset.nodes_per_edge))
    out = {k: {} for k in names}
    cost = {}
    rest = {k: rest_point(morphs[k], preset.free_end) * preset.voxel_size for k in names}
    if "sag_z" in quantities:
        p = settle.replace(actuation_amplitude=0.0, duration=0.15, sample_interval=0.005)
        res, wall = _run(p, engine, ms, 0.0)
        cost["sag_z"] = {"steps": res.steps, "dt": res.dt, "wall_s": wall}
        for b, k in enumerate(names):
            tr = res.trace[b]
            out[k]["sag_z"] = float(tr[-1, 3] - rest[k][2]) if res.ok[b] else None
            out[k]["sag_z_last_change"] = float(tr[-1, 3] - tr[-2, 3])
    if "mode1_hz" in quantities:
        p = base.replace(actuation_amplitude=0.0, duration=0.1, sample_interval=0.0005,
                         global_damping=0.003)
        res, wall = _run(p, engine, ms, 0.0)
        cost["mode1_hz"] = {"steps": res.steps, "dt": res.dt, "wall_s": wall}
        for b, k in enumerate(names):
            tr = res.trace[b]
            sel = tr[:, 0] > 0.005
            zs, f, zeta = fit_ringing(tr[sel, 0], tr[sel, 3])
            out[k]["mode1_hz"] = f if res.ok[b] else None
            out[k]["mode1_damping_ratio"] = zeta
    if "actuated_tip" in quantities:
        act = [k for k in names if morphs[k].n_active]
        if act:
            p = settle.replace(gravity=0.0, duration=0.15, sample_interval=0.005,
                             actuation_period=1000.0,
                             actuation_amplitude=preset.actuation_amplitude * LINEAR_FRACTION)
            res, wall = _run(p, engine, [morphs[k] for k in act], 0.25)
            cost["actuated_tip"] = {"steps": res.steps, "dt": res.dt, "wall_s": wall}
            for b, k in enumerate(act):
                tr = res.trace[b]
                d = (tr[-1, 1:4] - rest[k]) / LINEAR_FRACTION
                out[k]["actuated_tip"] = [float(v) for v in d] if res.ok[b] else None
                out[k]["actuated_tip_last_change"] = float(
                    np.abs(tr[-1, 1:4] - tr[-2, 1:4]).max() / LINEAR_FRACTION)
    return out, cost


def fem_z_amplitudes(morph: Morphology, phase_fields: list, preset: Preset, n: int,
                     element: str = "hexs2", joins: str = "face") -> dict:
    """The FE reference of the `z_amplitude` fitness: the peak-to-peak z of the free end in the
    steady, undamped response of the linear elastic body to its drive at the preset's period,
    for each phase field [nx, ny, nz] (cycles). Voxel v's eigenstrain a_v sin(w t' + 2 pi
    phi_v) is the sum of a sin(w t') load (strain a_v cos 2 pi phi_v) and a cos(w t') load
    (a_v sin 2 pi phi_v); each is solved with (K - w^2 M), the free end's z combined as the
    modulus of a complex amplitude. Linear: the lattice's large rotation and the fluid's
    quadratic drag are not in it."""
    from .fem import build_model

    t0 = time.perf_counter()
    model = build_model(morph, preset, n, element, joins=joins)
    if n > 1:
        model.use_coarse(build_model(morph, preset, 1, element, joins=joins))
    amp = morph.properties(preset).amplitude
    w = free_end_weights(morph, preset.free_end)
    omega = 2 * math.pi / preset.actuation_period
    out = []
    for ph in phase_fields:
        ph = 2 * math.pi * np.asarray(ph, dtype=float)
        zs = model.corner_mean(model.solve_shifted(
            model.eigenstrain_field_load(amp * np.cos(ph)), omega), w)[2]
        zc = model.corner_mean(model.solve_shifted(
            model.eigenstrain_field_load(amp * np.sin(ph)), omega), w)[2]
        out.append(2.0 * math.hypot(zs, zc))
    return {"n": n, "element": element, "joins": joins, "dofs": int(len(model.free)),
            "z_amplitude": out, "seconds": time.perf_counter() - t0,
            "max_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}
