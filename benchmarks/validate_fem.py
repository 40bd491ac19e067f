"""The engines against the finite-element reference (taichi_softbot.validation, scikit-fem).

    python benchmarks/validate_fem.py --json                    # every case, mass_spring and mpm
    python benchmarks/validate_fem.py --quick --json            # catheter_2 and the two blocks
    python benchmarks/validate_fem.py --cases block,catheter_2 --engines mass_spring
    python benchmarks/validate_fem.py --engines lattice_linear --nodes-per-edge 1,2,3
    python benchmarks/validate_fem.py --engines lattice_linear --poisson-ratio 0.25
    python benchmarks/validate_fem.py --engines none --cache-dir C   # FE only, into a cache
    python benchmarks/validate_fem.py --no-fem --cache-dir C         # engines only
    python benchmarks/validate_fem.py --cases catheter_2 --engines mass_spring --lattice-joins all

Prints one JSON object {"cases": [{"morphology", "preset", "engine", "quantity", "project",
"fem", "rel_error", "fem_previous", "fem_change", ...}], "fem": ..., "cost": ...} in SI units
(m, Hz). The FE values are serendipity (20-node) hexahedra at n = 1, 2, 3 elements per voxel
edge in turn (`--refinements`), each case refined until its quantities change by less than
1% (`--until`); voxels joined across shared faces only (`--joins face`; voxels that touch
only along an edge or at a corner are not joined, docs/validation.md); "fem" is the finest,
"fem_previous" the one before, "fem_change" their relative difference. `lattice_linear` is
the mass_spring lattice linearised at rest (validation/lattice_linear.py), which gives the
engine's static values to 0.1% (its first mode to 1.5% of the engine's ring-down fit) in
seconds to minutes at any `--nodes-per-edge`. `--volumetric off,on` runs the lattices
without and with their volumetric term (preset volumetric_stiffness: the material's nu;
without it the lattice has 1/4 whatever is set); `--poisson-ratio` sets the material's nu
for the FE model, MPM and the lattices with the term. With
--cache-dir every FE result and every engine value is kept as a file there and reused, so
separate processes can fill it and a last run assembles it.
"""
import argparse
import functools
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from taichi_softbot import load_preset  # noqa: E402
from taichi_softbot.errors import SoftbotError  # noqa: E402
from taichi_softbot.validation.cases import (QUANTITIES, fem_quantities,  # noqa: E402
                                             project_quantities, reference_morphologies)

# "lattice_linear": the mass_spring lattice linearised at rest (validation/lattice_linear.py),
# the engine's own springs, cells and masses solved directly, at any nodes_per_edge in minutes
ENGINES = ("mass_spring", "mpm", "lattice_linear")
LATTICES = ("mass_spring", "lattice_linear")


def log(msg):
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


class Cache:
    """One JSON file per key under a folder (or nothing without a folder)."""

    def __init__(self, folder):
        self.folder = Path(folder) if folder else None
        self.memory: dict = {}
        if self.folder:
            try:
                self.folder.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise SoftbotError(f"cannot create cache folder {self.folder}: {e}") from None

    def get(self, key):
        if key in self.memory:
            return self.memory[key]
        if self.folder and (self.folder / f"{key}.json").is_file():
            return json.loads((self.folder / f"{key}.json").read_text())
        return None

    def put(self, key, value):
        self.memory[key] = value
        if self.folder:
            (self.folder / f"{key}.json").write_text(json.dumps(value))
        return value


@functools.lru_cache(maxsize=None)
def file_preset(name: str):
    """The preset file `name` as written (read once per process): cache names record only
    where a run departs from it."""
    return load_preset(name)


def file_poisson_ratio(name: str) -> float:
    return float(file_preset(name).poisson_ratio)


def positive_ints(text: str, flag: str) -> list:
    """Comma-separated integers >= 1 of a command-line flag, or a one-line SoftbotError."""
    try:
        ns = [int(v) for v in text.split(",")]
    except ValueError:
        ns = []
    if not ns or min(ns) < 1:
        raise SoftbotError(f"{flag} takes comma-separated integers >= 1, not {text!r}")
    return ns


def component(result, q):
    """Which component of the quantity q is reported: the largest one of an actuated tip
    (in `result`, the finest FE result), None for the scalar quantities."""
    return max(range(3), key=lambda i: abs(result[q][i])) if q == "actuated_tip" else None


def scalar(value, comp):
    """A quantity's reported value: its component `comp` of a 3-vector, or itself."""
    return value if comp is None or value is None else value[comp]


def fem_key(preset, name, element, joins, n):
    """Cache name of one FE result: preset, case, element, joins, refinement and, where it is
    not the preset file's, the Poisson ratio."""
    key = f"fem_{preset.name}_{name}_{element}_{joins}_n{n}"
    nu = float(preset.poisson_ratio)
    return key if nu == file_poisson_ratio(preset.name) else key + f"_nu{nu:g}"


def seed_fem(cache, path, preset):
    """Put the FE series of an earlier run's JSON output in `cache` (a memory cache when no
    --cache-dir is given), so that only the engines are computed."""
    try:
        data = json.loads(Path(path).read_text())
        name_, series = data["preset"], data["fem"]
        nu = float(data.get("poisson_ratio", file_poisson_ratio(name_)))
        keys = [(fem_key(preset.replace(poisson_ratio=nu), name, r["element"], r["joins"],
                         r["n"]), r)
                for name, rows in series.items() for r in rows]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise SoftbotError(f"cannot read FE values from {path}: {e}") from None
    if name_ != preset.name:
        raise SoftbotError(f"{path}: FE values of preset '{name_}', not '{preset.name}'")
    if nu != float(preset.poisson_ratio):
        raise SoftbotError(f"{path}: FE values at Poisson ratio {nu:g}, not "
                           f"{float(preset.poisson_ratio):g}")
    for key, r in keys:
        cache.put(key, r)


def fem_change(fine, coarse) -> float:
    """Largest relative change of the quantities (each actuated tip by its largest component)
    from one refinement to the next."""
    out = 0.0
    for q in QUANTITIES:
        if q in fine and q in coarse:
            c = component(fine, q)
            out = max(out, abs(scalar(fine[q], c) / scalar(coarse[q], c) - 1.0))
    return out


def fem_series(name, morph, preset, refinements, element, cache, cached_only=False,
               joins="face", until=None):
    """The FE results of one case at each refinement in turn, stopping after the first whose
    quantities changed by less than `until` (relative) from the one before."""
    out = []
    for n in refinements:
        if until is not None and len(out) > 1 and fem_change(out[-1], out[-2]) < until:
            break
        key = fem_key(preset, name, element, joins, n)
        r = cache.get(key)
        if r is None and cached_only:
            continue
        if r is None:
            log(f"FE {name} {element} n={n} ...")
            r = cache.put(key, fem_quantities(morph, preset, n, element, joins=joins))
            log(f"FE {name} n={n}: {r['dofs']} DOFs, {r['seconds']:.0f} s")
        out.append(r)
    return out


def project_tag(preset, engine):
    """Cache name of an engine's values: the preset's, and where a run departs from the preset
    file: the lattice's joins, refinement and volumetric term, and the Poisson ratio of the
    engines that read it (MPM, the lattice with the term)."""
    tag = f"{preset.name}_{engine}"
    if engine in LATTICES and preset.joins == "all":
        tag += "_joins-all"
    if engine in LATTICES and int(preset.nodes_per_edge) != 1:
        tag += f"_n{int(preset.nodes_per_edge)}"
    uses_nu = engine == "mpm" or preset.volumetric_stiffness
    if engine in LATTICES and \
            preset.volumetric_stiffness != file_preset(preset.name).volumetric_stiffness:
        tag += "_vol" if preset.volumetric_stiffness else "_novol"
    nu = float(preset.poisson_ratio)
    if uses_nu and nu != file_poisson_ratio(preset.name):
        tag += f"_nu{nu:g}"     # the plain lattice has 1/4 whatever is set; MPM uses it
    return tag


def linear_values(morphs, preset, cache, cached_only=False):
    """The linearised lattice's values per morphology (one solve set per morphology)."""
    from taichi_softbot.validation.lattice_linear import linear_quantities

    engine = "lattice_linear"
    vals, cost = {}, {}
    tag = project_tag(preset, engine)
    for k, m in morphs.items():
        r = cache.get(f"project_{tag}_{k}")
        if r is None and not cached_only:
            log(f"{engine} n={preset.nodes_per_edge} {k} ...")
            r = cache.put(f"project_{tag}_{k}", linear_quantities(m, preset))
            log(f"{engine} {k}: {r['dofs']} DOFs, {r['seconds']:.0f} s")
        vals[k] = r or {}
        if r:
            cost[k] = {"dofs": r["dofs"], "wall_s": r["seconds"]}
    return vals, cost


def project_values(morphs, preset, engine, cache, cached_only=False):
    """Engine values per morphology and quantity, batched over the morphologies not cached."""
    vals = {k: {} for k in morphs}
    cost = {}
    if engine == "lattice_linear":
        return linear_values(morphs, preset, cache, cached_only)
    tag = project_tag(preset, engine)
    for q in QUANTITIES:
        todo = {}
        for k, m in morphs.items():
            r = cache.get(f"project_{tag}_{q}_{k}")
            if r is None and not (q == "actuated_tip" and not m.n_active):
                todo[k] = m
            elif r is not None:
                vals[k].update(r)
        if cache.get(f"cost_{tag}_{q}") is not None:
            cost[q] = cache.get(f"cost_{tag}_{q}")
        if todo and not cached_only:
            log(f"{engine} {q}: {len(todo)} morphologies ...")
            out, c = project_quantities(todo, preset, engine, quantities=(q,))
            cost[q] = cache.put(f"cost_{tag}_{q}",
                                dict(c.get(q), morphologies=list(todo)))
            log(f"{engine} {q}: {c.get(q)}")
            for k in todo:
                vals[k].update(cache.put(f"project_{tag}_{q}_{k}", out[k]))
    return vals, cost


def fmt(v):
    return "-" if v is None else f"{v:+.5g}"


def pct(v):
    return "-" if v is None else f"{100 * v:+.2f}%"


def rel(a, b):
    return None if a is None or b is None or b == 0 else a / b - 1.0


def extrapolate(values, ns):
    """Richardson extrapolation of the last three refinements: the observed order p of
    v(n) = v_inf + C n^-p and v_inf, or (None, None) where the changes do not shrink
    monotonically (no order to observe)."""
    from scipy.optimize import brentq

    (v1, v2, v3), (n1, n2, n3) = values[-3:], ns[-3:]
    if v2 == v3 or (v1 - v2) * (v2 - v3) <= 0:
        return None, None
    r = (v1 - v2) / (v2 - v3)
    f = lambda p: (n1 ** -p - n2 ** -p) / (n2 ** -p - n3 ** -p) - r  # noqa: E731
    if f(0.1) * f(10.0) > 0:
        return None, None
    p = brentq(f, 0.1, 10.0)
    C = (v1 - v2) / (n1 ** -p - n2 ** -p)
    return float(p), float(v3 - C * n3 ** -p)


def cases_of(name, series, proj, preset, engine):
    if not series:
        return []
    fine, prev = series[-1], series[-2] if len(series) > 1 else None
    rows = []
    for q in QUANTITIES:
        if q not in fine:
            continue
        row = {"morphology": name, "preset": preset.name, "engine": engine, "quantity": q,
               "poisson_ratio": float(preset.poisson_ratio)}
        if engine in LATTICES:
            row["nodes_per_edge"] = int(preset.nodes_per_edge)
            row["volumetric_stiffness"] = bool(preset.volumetric_stiffness)
        comp = component(fine, q)
        if comp is not None:
            row["component"] = "xyz"[comp]
        f, p = scalar(fine[q], comp), scalar(proj.get(q), comp)
        fp = scalar(prev[q], comp) if prev else None
        row.update(project=p, fem=f, rel_error=rel(p, f), fem_previous=fp,
                   fem_change=rel(f, fp), fem_n=fine["n"], fem_element=fine["element"])
        if len(series) >= 3:
            vals = [scalar(r[q], comp) for r in series]
            order, limit = extrapolate(vals, [r["n"] for r in series])
            row.update(fem_order=order, fem_extrapolated=limit,
                       fem_extrapolated_error=rel(f, limit))
        rows.append(row)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the JSON object only")
    ap.add_argument("--quick", action="store_true", help="catheter_2 and the two blocks")
    ap.add_argument("--cases", help="comma-separated morphology names (see --list)")
    ap.add_argument("--engines", default="mass_spring,mpm",
                    help="comma-separated engines (mass_spring, mpm, lattice_linear), or "
                         "'none' (default mass_spring,mpm)")
    ap.add_argument("--preset", default="physical")
    ap.add_argument("--no-fem", action="store_true", help="engine values only")
    ap.add_argument("--refinements", default="1,2,3",
                    help="FE elements per voxel edge, tried in turn (default 1,2,3)")
    ap.add_argument("--until", type=float, default=0.01, metavar="CHANGE",
                    help="stop refining a case once its quantities change by less than this "
                         "from the refinement before (default 0.01; 0: every refinement)")
    ap.add_argument("--element", default="hexs2", help="hex1, hex2 or hexs2")
    ap.add_argument("--joins", default="face", choices=("face", "all"),
                    help="FE voxels joined across shared faces only (default) or at every "
                         "shared vertex (the lattice's topology; does not converge where voxels "
                         "touch only along an edge or at a corner)")
    ap.add_argument("--lattice-joins", choices=("face", "all"),
                    help="the mass_spring lattice's joins (default: the preset's; 'all' is the "
                         "corner-node lattice, which joins edge and corner contacts)")
    ap.add_argument("--poisson-ratio", type=float, metavar="NU",
                    help="the material's Poisson ratio for the FE model, MPM and the lattices "
                         "with their volumetric term (default: the preset's; without it the "
                         "lattice has 1/4 whatever is set)")
    ap.add_argument("--volumetric", metavar="MODES",
                    help="the lattices without and/or with their volumetric term: off, on or "
                         "off,on (default: the preset's volumetric_stiffness)")
    ap.add_argument("--nodes-per-edge", metavar="NS",
                    help="the lattices' refinements, comma-separated (default: the preset's)")
    ap.add_argument("--cache-dir", help="keep and reuse every result as files here")
    ap.add_argument("--cached-only", action="store_true",
                    help="with --cache-dir: report what is cached, compute nothing (runs "
                         "with nothing cached are listed under not_cached)")
    ap.add_argument("--fem-from", metavar="JSON",
                    help="take the FE values from an earlier --json output (e.g. "
                         "results/validation/fem.json) instead of solving them again")
    ap.add_argument("--list", action="store_true", help="list the case names and exit")
    args = ap.parse_args(argv)
    try:
        morphs = reference_morphologies(quick=args.quick)
        if args.list:
            print("\n".join(morphs))
            return 0
        if args.cases:
            want = [c.strip() for c in args.cases.split(",") if c.strip()]
            unknown = [c for c in want if c not in morphs]
            if unknown:
                raise SoftbotError(f"unknown case(s) {', '.join(unknown)}; known: "
                                   f"{', '.join(morphs)}")
            morphs = {k: morphs[k] for k in want}
        engines = [] if args.engines == "none" else [e.strip() for e in args.engines.split(",")]
        bad = [e for e in engines if e not in ENGINES]
        if bad:
            raise SoftbotError(f"unknown engine(s) {', '.join(bad)}; known: {', '.join(ENGINES)}")
        refinements = positive_ints(args.refinements, "--refinements")
        preset = load_preset(args.preset)
        if args.lattice_joins:
            preset = preset.replace(joins=args.lattice_joins)
        if args.poisson_ratio is not None:
            if not 0.0 <= args.poisson_ratio < 0.5:
                raise SoftbotError(f"--poisson-ratio must lie in [0, 0.5), not "
                                   f"{args.poisson_ratio}")
            preset = preset.replace(poisson_ratio=args.poisson_ratio)
        ns = [int(preset.nodes_per_edge)]
        if args.nodes_per_edge is not None:
            ns = positive_ints(args.nodes_per_edge, "--nodes-per-edge")
        vols = [bool(preset.volumetric_stiffness)]
        if args.volumetric is not None:
            words = [v.strip() for v in args.volumetric.split(",")]
            if not words or any(v not in ("off", "on") for v in words):
                raise SoftbotError(f"--volumetric takes off, on or off,on, not "
                                   f"{args.volumetric!r}")
            vols = [v == "on" for v in words]
        # (engine, its preset): the lattices at every n and volumetric mode asked for, MPM once
        runs = [(e, preset.replace(nodes_per_edge=n, volumetric_stiffness=v)) for e in engines
                for v in (vols if e in LATTICES else vols[:1])
                for n in (ns if e in LATTICES else ns[:1])]
        cache = Cache(args.cache_dir)
        if args.fem_from:
            seed_fem(cache, args.fem_from, preset)
        t0 = time.perf_counter()
        out = {"preset": preset.name, "fem_element": args.element, "fem_joins": args.joins,
               "lattice_joins": preset.joins,
               "nodes_per_edge": ns, "volumetric_stiffness": vols,
               "poisson_ratio": float(preset.poisson_ratio),
               "refinements": refinements, "until": args.until,
               "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
               "load_average_start": os.getloadavg(), "command": " ".join(sys.argv),
               "cases": [], "fem": {}, "project": {}, "cost": {}}
        proj = {}
        for e, p in runs:
            key = e
            if e in LATTICES and len(vols) > 1:
                key += "_vol" if p.volumetric_stiffness else "_plain"
            if e in LATTICES and len(ns) > 1:
                key += f"_n{p.nodes_per_edge}"
            proj[key], out["cost"][key] = project_values(morphs, p, e, cache, args.cached_only)
            out["project"][key] = proj[key]
        if not args.no_fem:
            for k, m in morphs.items():
                out["fem"][k] = fem_series(k, m, preset, refinements, args.element, cache,
                                           args.cached_only, args.joins,
                                           args.until or None)
                for (e, p), key in zip(runs, proj):
                    rows = cases_of(k, out["fem"][k], proj[key][k], p, e)
                    if args.cached_only and not any(r["project"] is not None for r in rows):
                        out.setdefault("not_cached", []).append(f"{key} {k}")
                        continue
                    out["cases"] += rows
        out["wall_s"] = time.perf_counter() - t0
        out["load_average_end"] = os.getloadavg()
    except SoftbotError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not args.json:
        for c in out["cases"]:
            n = f" n={c['nodes_per_edge']}" if "nodes_per_edge" in c else ""
            n += " vol" if c.get("volumetric_stiffness") else ""
            print(f"{c['morphology']:>20} {c['engine'] + n:>16} {c['quantity']:>12} "
                  f"project {fmt(c['project'])} fem {fmt(c['fem'])} err "
                  f"{pct(c['rel_error'])} (fem change {pct(c['fem_change'])})", file=sys.stderr)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
