"""Finite-difference check of the autodiff phase gradient (the `gradcheck` command).

Central differences (f(phi + h d) - f(phi - h d)) / 2h through the plain forward Simulator (one
batch holds every perturbed copy), along K random unit directions over the active voxels and
along single voxels (the largest |gradient| ones plus random others).

The engines are piecewise smooth (contact on/off, contact-list rebuilds, the voxel_body bond's
small/large-angle switch, floor stick/slip): a switch inside [phi - h d, phi + h d] makes the
central difference that of neither branch. Each check therefore takes the one-sided
differences at three scales, h, h/10 and h/100. A scale s is resolved when f is smooth there
to within `kink_tol` (relative): the forward-minus-backward gaps at s and s/10 scale as the
curvature term (gap(s) = 10 gap(s/10)), and the central differences at s and s/10 agree (on a
smooth stretch they differ by s^2 / 6 times the third derivative). The check compares
autodiff with the central difference at the largest resolved scale ("h_used": h, else h/10);
with neither resolved (a kink within h/10, or switches dense at every scale, as on a body in
many contacts) it is marked "smooth": false. max_rel_error is taken over the smooth checks.
"""
from __future__ import annotations

import numpy as np

from .engines.base import sample_times
from .errors import SoftbotError
from .morphology import Morphology
from .preset import Preset, load_preset
from .simulator import Simulator


def preset_with_steps(preset: Preset, steps: int | None, engine: str | None = None) -> Preset:
    """The preset (optionally on another engine) cut to run exactly `steps` steps; the trace
    interval shrinks if needed so that at least two samples fall in the run. A cut shorter
    than the settle phase drops it (settle_time 0): the drive is then on from the start, so
    that the phases matter (e.g. physical, --steps 1000: 11 ms of drive, no settling)."""
    p = preset.replace(engine=engine) if engine else preset
    if not steps:
        return p
    if steps < 2:
        raise SoftbotError(f"--steps must be at least 2, got {steps}")
    dt = p.dt
    if dt is None:           # the engine's rule depends on the preset's materials only
        probe = p.replace(free_end="x_face")             # any free end of the probe block
        dt = Simulator(probe).time_step([Morphology.block((2, 1, 1), material=1)])
    total = (steps - 0.5) * dt
    changes = {"duration": max(total - p.settle_time, 0.5 * dt)}
    if total < p.settle_time:
        changes["settle_time"] = 0.0
        changes["duration"] = total
    p = p.replace(**changes)
    run = p.total_time - p.settle_time
    if run < 2 * p.sample_interval:
        p = p.replace(sample_interval=max(run / 4.0, dt))
    n, _ = sample_times(dt, p.total_time, p.sample_interval, start=p.settle_time)
    if n != steps:
        raise SoftbotError(f"could not cut preset '{p.name}' to {steps} steps (got {n})")
    return p


KINK_TOL = 1e-4   # relative one-sided gap (beyond the curvature term) that marks a kink


def kink_gap(fwd_h: float, bwd_h: float, fwd_h10: float, bwd_h10: float) -> float:
    """Part of the forward-minus-backward gaps that no smooth function explains: a smooth f
    has gap(h) = h f'' + O(h^3), so gap(h) - 10 gap(h/10) = O(h^3); a slope jump J at
    distance x < h from the point leaves about J (1 - x/h) there (x > h/10) or
    J (99 x/h - 9) (x < h/10)."""
    g_h, g_h10 = fwd_h - bwd_h, fwd_h10 - bwd_h10
    return abs(g_h - 10.0 * g_h10)


def classify(ad: float, f0: float, fs, steps_h, floor: float = 0.0,
             kink_tol: float = KINK_TOL) -> dict:
    """One check: autodiff `ad` against differences of f(phi +- s d) (`fs` = [f(+s0), f(-s0),
    f(+s1), f(-s1), f(+s2), f(-s2)] for the scales `steps_h`, largest first) at the largest
    resolved scale. Relative to max(|ad|, |fd|, floor)."""
    fwd = [float((fs[2 * i] - f0) / s) for i, s in enumerate(steps_h)]
    bwd = [float((f0 - fs[2 * i + 1]) / s) for i, s in enumerate(steps_h)]
    cd = [(a + b) / 2.0 for a, b in zip(fwd, bwd)]
    den = max(abs(ad), abs(cd[0]), floor, 1e-300)
    # scale i resolved: gaps that scale as curvature, central differences that agree
    n = len(steps_h) - 1
    gaps = [kink_gap(fwd[i], bwd[i], fwd[i + 1], bwd[i + 1]) / den for i in range(n)]
    spread = [abs(cd[i] - cd[i + 1]) / den for i in range(n)]
    ok = [gaps[i] <= kink_tol and spread[i] <= kink_tol for i in range(n)]
    i = next((j for j in range(n) if ok[j]), None)
    smooth = i is not None
    i = i if smooth else 0                       # an unresolved check is reported at h
    den = max(abs(ad), abs(cd[i]), floor, 1e-300)
    return {"smooth": smooth, "h_used": steps_h[i], "fd": cd[i], "gap": gaps[i],
            "spread": spread[i], "rel": abs(ad - cd[i]) / den, "forward": fwd,
            "backward": bwd, "central": cd}


def gradcheck(preset: Preset, morph: Morphology, phase: np.ndarray, rng: np.random.Generator,
              directions: int = 4, voxels: int = 4, h: float = 1e-6, metric: str | None = None,
              arch: str = "cpu", kink_tol: float = KINK_TOL) -> dict:
    """Compare d fitness / d phase with central differences, telling kinks from errors;
    returns a summary dict (see the module docstring)."""
    from .grad import value_and_grad
    metric = metric or preset.metric
    phase = np.asarray(phase, dtype=np.float64)
    fit, g = value_and_grad(preset, [morph], phase[None], metric=metric, arch=arch)
    fit, g = float(fit[0]), g[0]
    if not np.isfinite(fit):
        raise SoftbotError(f"{morph.name}: the run failed (NaN fitness); no gradient to check")
    act = morph.active
    n_act = int(act.sum())
    if n_act == 0:
        raise SoftbotError(f"{morph.name}: no active voxel, the phase gradient is zero")
    dirs = []
    for _ in range(directions):
        d = np.where(act, rng.standard_normal(morph.shape), 0.0)
        dirs.append(("direction", d / np.linalg.norm(d)))
    order = np.argsort(-np.abs(np.where(act, g, 0.0)).ravel())
    idx = list(order[:max(voxels // 2, 1)])
    rest = [i for i in np.flatnonzero(act.ravel()) if i not in idx]
    if rest and voxels > len(idx):
        idx += list(rng.choice(rest, size=min(voxels - len(idx), len(rest)), replace=False))
    for i in idx[:voxels]:
        d = np.zeros(morph.shape)
        d.flat[i] = 1.0
        dirs.append(("voxel", d))
    steps_h = [h, h / 10.0, h / 100.0]
    # one batch: the point itself, then per check phi +- s d for s = h, h/10, h/100
    batch = np.concatenate([phase[None]] + [[phase + sgn * s * d for s in steps_h
                                             for sgn in (1.0, -1.0)] for _, d in dirs])
    f_all = Simulator(preset, arch=arch).run([morph], batch).fitness(metric)
    f0, fpm = float(f_all[0]), f_all[1:].reshape(-1, 2 * len(steps_h))
    scale = float(np.abs(g).max())
    rows, worst, worst_all, kinks = [], 0.0, 0.0, []
    for k, ((kind, d), fs) in enumerate(zip(dirs, fpm)):
        ad = float((g * d).sum())
        floor = 1e-3 * scale if kind == "voxel" else 0.0
        c = classify(ad, f0, fs, steps_h, floor, kink_tol)
        smooth, h_used, fd, gap, rel = c["smooth"], c["h_used"], c["fd"], c["gap"], c["rel"]
        fwd, bwd, cd = c["forward"], c["backward"], c["central"]
        worst_all = max(worst_all, rel)
        if smooth:
            worst = max(worst, rel)
        else:
            kinks.append(k)
        row = {"kind": kind, "autodiff": ad, "finite_difference": fd, "rel_error": rel,
               "smooth": smooth, "h_used": h_used, "kink_gap": gap,
               "scale_spread": c["spread"],
               "one_sided": {"forward_h": fwd[0], "backward_h": bwd[0],
                             "forward_h10": fwd[1], "backward_h10": bwd[1],
                             "forward_h100": fwd[2], "backward_h100": bwd[2]},
               "finite_difference_h10": cd[1], "finite_difference_h100": cd[2]}
        if kind == "voxel":
            row["voxel"] = [int(c) for c in np.unravel_index(int(np.flatnonzero(d)[0]),
                                                             morph.shape)]
        rows.append(row)
    return {"preset": preset.name, "engine": preset.engine, "morphology": morph.name,
            "metric": metric, "fitness": fit, "h": h, "precision": preset.precision,
            # the run's window: the drive is off for settle_time, on until total_time (s)
            "settle_time": preset.settle_time, "total_time": preset.total_time,
            "directions": directions, "voxels": len(idx[:voxels]),
            # over the smooth checks (None if no check is resolved)
            "max_rel_error": worst if len(kinks) < len(rows) else None,
            "max_rel_error_all": worst_all, "kink_tol": kink_tol,
            "smooth_checks": len(rows) - len(kinks), "non_smooth": kinks,
            "grad_max_abs": scale, "checks": rows}


# ---- command line ------------------------------------------------------------------------------
def add_arguments(ap, check: bool) -> None:
    """Arguments of the gradcheck (check=True) and sensitivity subcommands."""
    ap.add_argument("--morphology", required=True, help="set member name (catheter_2) or file")
    ap.add_argument("--preset", default="paper", help="preset name or YAML file (default paper)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--phase", type=float, help="one phase offset (cycles) for every voxel")
    g.add_argument("--phases", help=".npy array [nx, ny, nz] of phase offsets in cycles")
    ap.add_argument("--engine", default=None, help="engine (default: the preset's)")
    ap.add_argument("--steps", type=int, default=None, help="cut the run to N steps")
    ap.add_argument("--metric", default=None, help="fitness metric (default: the preset's)")
    ap.add_argument("--seed", type=int, default=0, help="random phases and directions")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    if check:
        ap.add_argument("--directions", type=int, default=4, help="random directions K")
        ap.add_argument("--voxels", type=int, default=4, help="single-voxel checks")
        ap.add_argument("--h", type=float, default=1e-6, help="finite-difference step [cycles]")
        ap.add_argument("--kink-tol", type=float, default=KINK_TOL,
                        help="relative kink gap and scale spread above which a scale is not "
                             "resolved")
        ap.add_argument("--out", default=None, help="also write a sensitivity map here")
    else:
        ap.add_argument("--out", required=True, help="output folder")


def _setup(args):
    from .library import load_morphology
    morph = load_morphology(args.morphology)
    if args.seed < 0:
        raise SoftbotError(f"--seed must be >= 0, got {args.seed}")
    rng = np.random.default_rng(args.seed)
    if args.phases is not None:
        try:
            phase = np.load(args.phases, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise SoftbotError(f"{args.phases}: cannot read a .npy phase array: {exc}") from None
        if phase.shape != morph.shape:
            raise SoftbotError(f"{args.phases}: phase array has shape {phase.shape}, expected "
                               f"{morph.shape}")
        if phase.dtype.kind not in "biuf" or not np.isfinite(phase).all():
            raise SoftbotError(f"{args.phases}: phase offsets must be finite numbers (cycles)")
        phase = phase.astype(np.float64)
    elif args.phase is not None:
        if not np.isfinite(args.phase):
            raise SoftbotError(f"--phase must be a finite number of cycles, got {args.phase}")
        phase = np.full(morph.shape, float(args.phase))
    else:                        # random phases: no symmetry leaves a rotation exactly zero
        phase = rng.random(morph.shape)
    preset = preset_with_steps(load_preset(args.preset), args.steps, args.engine)
    return preset, morph, phase, rng


def gradcheck_command(args) -> int:
    import json
    if args.directions < 0 or args.voxels < 0 or args.directions + args.voxels == 0:
        raise SoftbotError("--directions and --voxels must be >= 0, not both 0")
    if not args.h > 0:
        raise SoftbotError(f"--h must be positive, got {args.h}")
    if not args.kink_tol > 0:
        raise SoftbotError(f"--kink-tol must be positive, got {args.kink_tol}")
    preset, morph, phase, rng = _setup(args)
    res = gradcheck(preset, morph, phase, rng, directions=args.directions,
                    voxels=args.voxels, h=args.h, metric=args.metric, arch=args.arch,
                    kink_tol=args.kink_tol)
    if args.out:
        from .sensitivity import sensitivity_map
        res["sensitivity"] = sensitivity_map(preset, morph, phase, args.out, args.metric,
                                             args.arch)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{res['morphology']}, preset {res['preset']} ({res['engine']}, "
              f"{res['precision']}), {res['metric']} = {res['fitness'] * 1e3:+.6f} mm, "
              f"h = {res['h']:g} cycles")
        for r in res["checks"]:
            where = f" {tuple(r['voxel'])}" if r["kind"] == "voxel" else ""
            print(f"  {r['kind']:9s}{where:14s} autodiff {r['autodiff']:+.9e}  "
                  f"central diff {r['finite_difference']:+.9e}  rel {r['rel_error']:.2e}"
                  + ("" if r["h_used"] == res["h"] or not r["smooth"]
                     else "  (resolved at h/10)")
                  + ("" if r["smooth"] else f"  unresolved (kink gap {r['kink_gap']:.1e}, "
                                            f"scale spread {r['scale_spread']:.1e})"))
        worst = res["max_rel_error"]
        print(f"worst relative error over {res['smooth_checks']} smooth checks "
              + (f"{worst:.3e}" if worst is not None else "-")
              + (f"; {len(res['non_smooth'])} checks unresolved by differences (all: "
                 f"{res['max_rel_error_all']:.3e})" if res["non_smooth"] else ""))
    return 0


def sensitivity_command(args) -> int:
    import json
    from .sensitivity import sensitivity_map
    preset, morph, phase, _ = _setup(args)
    res = sensitivity_map(preset, morph, phase, args.out, args.metric, args.arch)
    print(json.dumps(res) if args.json else
          f"{res['morphology']}: {res['metric']} = {res['fitness'] * 1e3:+.4f} mm, "
          f"|grad| max {res['grad_max_abs'] * 1e3:.4g} mm/cycle -> {args.out}")
    return 0
