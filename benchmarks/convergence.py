"""Convergence of the clean presets' fitness in time step and lattice refinement.

The fitness (each preset's own metric) of the three authors' SAMs under 5 random phase fields
(one seeded Generator; 15 pairs) at dt and dt / 2 and, for mass_spring presets, at
nodes_per_edge n = 1, 2, 3. Each configuration is one batch; its fitness and wall time are
appended to --out as one JSON line when it finishes, so a long study can be run in parts
(--configs) and read back (--report). --body strip runs a 10x2x2 strip instead of the SAMs. The relative changes printed compare n with n + 1 at
dt, and dt with dt / 2 at each n, pair by pair.

    python benchmarks/convergence.py --json                       # the whole study
    python benchmarks/convergence.py --configs physical:1:1 physical:1:0.5 --out runs.jsonl
    python benchmarks/convergence.py --report runs.jsonl --json   # changes of what was run
    python benchmarks/convergence.py --linear 1,2,3 --fields 1    # the linearised lattice
    python benchmarks/convergence.py --fem 1,2,3                  # its FE reference
    python benchmarks/convergence.py --linear 1,2,3 --volumetric  # with the volumetric term

A configuration is PRESET:N:DT_FACTOR (N ignored by voxel_body presets). --pairs K runs only
the first K pairs (SAM-major), --duration S overrides the preset's duration (then the JSON
says so: a shortened run is not the preset's fitness). --volumetric turns the mass_spring
lattice's volumetric term on (preset volumetric_stiffness: the material's Poisson ratio).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

DEFAULT_CONFIGS = ([f"physical:{n}:{f}" for n in (1, 2, 3) for f in (1, 0.5)]
                   + ["paper-clean:1:1", "paper-clean:1:0.5"])


def strip() -> "Morphology":
    """A 10 x 2 x 2 cm strip of 1 cm voxels, its bottom layer active beyond the clamp: a small
    body for refinement studies that fit a loaded CPU (n = 3 is 1080 cells)."""
    from taichi_softbot.morphology import Morphology
    mats = np.ones((10, 2, 2), np.uint8)
    mats[1:, :, 0] = 3
    return Morphology(mats, name="strip10x2x2")


def _pairs(seed: int, n_fields: int, body: str = "authors"):
    from taichi_softbot.library import load_set
    sams = list(load_set("authors")) if body == "authors" else [strip()]
    rng = np.random.default_rng(seed)
    fields = rng.uniform(0, 1, (n_fields,) + sams[0].shape)
    morphs = [m for m in sams for _ in range(n_fields)]
    phases = np.stack([fields[k] for _ in sams for k in range(n_fields)])
    names = [f"{m.name}/random{k}" for m in sams for k in range(n_fields)]
    return morphs, phases, names


def run_config(spec: str, seed=0, n_fields=5, pairs=None, duration=None,
               body="authors", arch="cpu", volumetric=False) -> dict:
    from taichi_softbot import Simulator, load_preset
    name, n, f = spec.split(":")
    base = load_preset(name)
    if base.engine == "mass_spring":
        base = base.replace(nodes_per_edge=int(n),
                            volumetric_stiffness=volumetric or base.volumetric_stiffness)
    if duration is not None:
        base = base.replace(duration=float(duration))
    morphs, phases, names = _pairs(seed, n_fields, body)
    if pairs:
        morphs, phases, names = morphs[:pairs], phases[:pairs], names[:pairs]
    dt0 = Simulator(base, arch=arch).time_step(morphs[:1])
    p = base.replace(dt=dt0 * float(f))
    t0 = time.perf_counter()
    res = Simulator(p, arch=arch).run(morphs, phases)
    wall = time.perf_counter() - t0
    return {"config": spec, "preset": name, "engine": p.engine,
            "nodes_per_edge": int(n) if p.engine == "mass_spring" else None,
            "volumetric_stiffness": bool(p.volumetric_stiffness), "dt_factor": float(f),
            "dt": res.dt, "steps": res.steps, "metric": p.metric,
            "duration": p.duration, "shortened": duration is not None, "body": body,
            "pairs": names, "fitness": [float(v) for v in res.fitness(p.metric)],
            "failed": int((~res.ok).sum()), "wall_s": wall, "arch": arch, "load": list(os.getloadavg())}


def _study(seed, n_fields, pairs, body, poisson_ratio=None, volumetric=False):
    """The physical preset of the linearised and FE studies (with the material's nu
    `poisson_ratio`, the lattice's volumetric term where asked) and their pairs (the first
    `pairs` of them): (preset, morphologies, phases, names)."""
    from taichi_softbot import load_preset
    base = load_preset("physical")
    base = base.replace(volumetric_stiffness=volumetric or base.volumetric_stiffness)
    if poisson_ratio is not None:
        base = base.replace(poisson_ratio=float(poisson_ratio))
    morphs, phases, names = _pairs(seed, n_fields, body)
    if pairs:
        morphs, phases, names = morphs[:pairs], phases[:pairs], names[:pairs]
    return base, morphs, phases, names


def run_linear(ns=(1, 2, 3), seed=0, n_fields=5, pairs=None, body="authors",
               volumetric=False, poisson_ratio=None) -> list:
    """The physical preset's lattice linearised at rest (validation/lattice_linear.py) at each
    refinement n: the periodic peak-to-peak z of the free end at the drive frequency (the
    linear z_amplitude) and the static gravity sag, per pair, with the wall time; volumetric:
    with the lattice's volumetric term (of the material's nu, or poisson_ratio)."""
    import math
    from taichi_softbot.validation.lattice_linear import linear_lattice
    base, morphs, phases, names = _study(seed, n_fields, pairs, body, poisson_ratio,
                                         volumetric)
    rows = []
    for n in ns:
        p = base.replace(nodes_per_edge=int(n))
        for m, ph, nm in zip(morphs, phases, names):
            t0 = time.perf_counter()
            ll = linear_lattice(m, ph, p)
            za = ll.periodic_z_amplitude(2 * math.pi / p.actuation_period)
            sag = ll.static_z(ll.gravity(p.gravity))
            rows.append({"pair": nm, "nodes_per_edge": int(n), "dofs": int(len(ll.free)),
                         "volumetric_stiffness": bool(p.volumetric_stiffness),
                         "poisson_ratio": float(p.poisson_ratio),
                         "z_amplitude_linear": float(za), "sag_z": float(sag),
                         "wall_s": time.perf_counter() - t0, "load": list(os.getloadavg())})
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    return rows


def run_fem(ns=(1, 2, 3), seed=0, n_fields=5, pairs=None, body="authors",
            poisson_ratio=None) -> list:
    """The FE reference of the same pairs' z_amplitude (validation/cases.py fem_z_amplitudes:
    the linear elastic body's steady undamped response to its drive) at n elements per voxel
    edge; the fields of one SAM share its model. poisson_ratio overrides the preset's nu."""
    from taichi_softbot.validation.cases import fem_z_amplitudes
    base, morphs, phases, names = _study(seed, n_fields, pairs, body, poisson_ratio)
    rows = []
    for n in ns:
        for sam in dict.fromkeys(m.name for m in morphs):
            idx = [i for i, m in enumerate(morphs) if m.name == sam]
            r = fem_z_amplitudes(morphs[idx[0]], [phases[i] for i in idx], base, int(n))
            for i, za in zip(idx, r["z_amplitude"]):
                rows.append({"pair": names[i], "fem_n": int(n), "dofs": r["dofs"],
                             "poisson_ratio": float(base.poisson_ratio),
                             "z_amplitude_fem": float(za), "sam_wall_s": r["seconds"],
                             "load": list(os.getloadavg())})
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    return rows


def _refinements(text: str, flag: str) -> list:
    """Comma-separated refinements >= 1 of --linear / --fem (validate_fem.py's parser), or a
    one-line exit."""
    from taichi_softbot.errors import SoftbotError
    from validate_fem import positive_ints
    try:
        return positive_ints(text, flag)
    except SoftbotError as e:
        sys.exit(f"error: {e}")


def _check_config(spec: str) -> None:
    """A configuration PRESET:N:DT_FACTOR with a known preset, N >= 1 and DT_FACTOR > 0, or a
    one-line exit (before anything runs)."""
    from taichi_softbot import load_preset
    from taichi_softbot.errors import SoftbotError
    parts = spec.split(":")
    try:
        ok = len(parts) == 3 and int(parts[1]) >= 1 and float(parts[2]) > 0
    except ValueError:
        ok = False
    if not ok:
        sys.exit(f"error: configuration {spec!r} is not PRESET:N:DT_FACTOR (N >= 1, "
                 f"DT_FACTOR > 0)")
    try:
        load_preset(parts[0])
    except SoftbotError as e:
        sys.exit(f"error: configuration {spec!r}: {e}")


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    k = min(len(a), len(b))
    return np.abs(a[:k] - b[:k]) / np.abs(b[:k])


def changes(rows) -> list:
    """Pair-by-pair relative changes: dt -> dt / 2 at each (preset, n), n -> n + 1 at dt."""
    by = {(r["preset"] + (" (volumetric)" if r.get("volumetric_stiffness") else ""),
           r["nodes_per_edge"], r["dt_factor"], r["duration"], r.get("body", "authors")): r
          for r in rows}
    out = []
    for (pr, n, f, d, bo), r in by.items():
        half = by.get((pr, n, f / 2, d, bo))
        if half is not None:
            rel = _rel(half["fitness"], r["fitness"])
            out.append({"preset": pr, "change": f"dt x{f} -> x{f / 2}", "nodes_per_edge": n,
                        "duration": d, "body": bo, "pairs": len(rel), "max_rel": float(rel.max()),
                        "median_rel": float(np.median(rel))})
        if n is not None:
            nxt = by.get((pr, n + 1, f, d, bo))
            if nxt is not None:
                rel = _rel(nxt["fitness"], r["fitness"])
                out.append({"preset": pr, "change": f"n {n} -> {n + 1}", "dt_factor": f,
                            "duration": d, "body": bo, "pairs": len(rel), "max_rel": float(rel.max()),
                            "median_rel": float(np.median(rel))})
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=DEFAULT_CONFIGS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fields", type=int, default=5, help="random phase fields per SAM")
    ap.add_argument("--pairs", type=int, default=None, help="only the first K pairs")
    ap.add_argument("--duration", type=float, default=None, help="override the duration, s")
    ap.add_argument("--body", choices=["authors", "strip"], default="authors",
                    help="the authors' SAMs, or the small 10x2x2 strip (strip())")
    ap.add_argument("--arch", default="cpu", help="Taichi backend (cpu, cuda, ...)")
    ap.add_argument("--out", metavar="FILE", help="append each configuration as a JSON line")
    ap.add_argument("--report", metavar="FILE", help="read configurations run before")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--linear", metavar="NS", help="comma-separated n: the linearised lattice's "
                    "z_amplitude and sag instead of engine runs (validation/lattice_linear.py)")
    ap.add_argument("--fem", metavar="NS", help="comma-separated n: the FE reference's "
                    "z_amplitude of the same pairs (validation/cases.py fem_z_amplitudes)")
    ap.add_argument("--poisson-ratio", type=float, metavar="NU",
                    help="with --fem, or --linear --volumetric: the material's nu (default the "
                         "preset's; the lattice without its volumetric term has 1/4 whatever "
                         "is set)")
    ap.add_argument("--volumetric", action="store_true",
                    help="the mass_spring lattice with its volumetric term (the material's nu)")
    a = ap.parse_args(argv)
    if a.fem and a.linear:
        sys.exit("error: --fem and --linear are separate studies; give one")
    nu_ok = a.fem or (a.linear and a.volumetric)
    if a.poisson_ratio is not None and not (nu_ok and 0.0 <= a.poisson_ratio < 0.5):
        sys.exit("error: --poisson-ratio goes with --fem or --linear --volumetric and must lie "
                 f"in [0, 0.5), not {a.poisson_ratio}")
    if a.volumetric and a.fem:
        sys.exit("error: --volumetric is the lattice's; the FE reference has the material's nu")
    if a.fem:
        rows = run_fem(_refinements(a.fem, "--fem"), a.seed, a.fields, a.pairs, a.body,
                       a.poisson_ratio)
        print(json.dumps({"fem": rows}, indent=1))
        return {"fem": rows}
    if a.linear:
        from taichi_softbot.errors import SoftbotError
        try:
            rows = run_linear(_refinements(a.linear, "--linear"), a.seed, a.fields, a.pairs,
                              a.body, a.volumetric, a.poisson_ratio)
        except SoftbotError as e:
            sys.exit(f"error: {e}")
        print(json.dumps({"linear": rows}, indent=1))
        return {"linear": rows}
    rows = []
    if a.report:
        with open(a.report) as fh:
            rows = [json.loads(line) for line in fh if line.strip()]
    else:
        for spec in a.configs:
            _check_config(spec)
        for spec in a.configs:
            row = run_config(spec, a.seed, a.fields, a.pairs, a.duration, a.body, a.arch,
                             a.volumetric)
            rows.append(row)
            if a.out:
                with open(a.out, "a") as fh:
                    fh.write(json.dumps(row) + "\n")
            if not a.json:
                print(f"{spec}: dt {row['dt']:.3g} s, {row['steps']} steps, "
                      f"{row['wall_s']:.1f} s, failed {row['failed']}", flush=True)
    out = {"runs": rows, "changes": changes(rows)}
    if a.json:
        print(json.dumps(out, indent=1))
    else:
        for c in out["changes"]:
            print(f"{c['preset']} ({c['body']}) {c['change']}: max {100 * c['max_rel']:.2f}%, median "
                  f"{100 * c['median_rel']:.2f}% over {c['pairs']} pairs")
    return out


if __name__ == "__main__":
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
    main()
