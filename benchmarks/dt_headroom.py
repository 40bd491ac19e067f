"""How far the `physical` preset's time step is from the lattice's stability limit.

Runs the preset's whole duration on several morphologies with random phases at multiples f of
the default step (dt_fraction 0.9 f) and prints, per f, dt, how many pairs stayed stable and the
largest change of dz against f = 1 (mm). Slow: about a minute of CPU per factor.

    python benchmarks/dt_headroom.py [--factors 1 1.6 2 2.4] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np


def main(argv=None) -> dict:
    from taichi_softbot import Simulator, load_preset
    from taichi_softbot.library import load_set
    from taichi_softbot.morphology import Morphology

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--factors", type=float, nargs="+", default=[1.0, 1.6, 2.0, 2.4])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="FILE")
    a = ap.parse_args(argv)
    base = load_preset("physical")
    morphs = (list(load_set("authors")) + list(load_set("nf"))[:2] + list(load_set("nw"))[:1]
              + [Morphology.with_shell(name="full")])
    phases = np.random.default_rng(a.seed).uniform(0, 1, (len(morphs),) + morphs[0].shape)
    out = {"morphologies": [m.name for m in morphs], "load_before": list(os.getloadavg()),
           "factors": {}}
    ref = None
    for f in a.factors:
        r = Simulator(base.replace(dt_fraction=base.dt_fraction * f)).run(morphs, phases)
        dz = r.fitness("dz") * 1e3
        ref = dz if ref is None else ref
        row = {"dt": r.dt, "stable": int(r.ok.sum()), "pairs": len(morphs),
               "max_abs_dz_change_mm": float(np.nanmax(np.abs(dz - ref))) if r.ok.any()
               else None}
        out["factors"][str(f)] = row
        print(f"f {f:.2f}: dt {r.dt:.4g} s, stable {row['stable']}/{len(morphs)}, "
              f"max |dz - dz(f=1)| {row['max_abs_dz_change_mm']} mm", flush=True)
    out["load_after"] = list(os.getloadavg())
    print(json.dumps(out))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return out


if __name__ == "__main__":
    main()
