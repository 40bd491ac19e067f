"""gradcheck on the authors' SAMs: max relative error over the smooth checks and the checks
that straddle a kink, per (preset, morphology, phase), runs cut to --steps steps.

    python benchmarks/gradcheck_sams.py --steps 1000 [--presets paper paper-clean physical]
        [--phases 0 0.1 0.25 random] [--morphologies catheter_1 catheter_2 catheter_3]

Prints one JSON object per line (with the worst smooth check in full), then a summary line
{"steps": ..., "worst_smooth": ..., "smooth": ..., "non_smooth": ...} (counts of checks).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from taichi_softbot.grad_check import gradcheck, preset_with_steps  # noqa: E402
from taichi_softbot.library import load_morphology  # noqa: E402
from taichi_softbot.preset import load_preset  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--presets", nargs="+", default=["paper", "paper-clean", "physical"])
    ap.add_argument("--phases", nargs="+", default=["0", "0.1", "0.25", "random"])
    ap.add_argument("--morphologies", nargs="+",
                    default=["catheter_1", "catheter_2", "catheter_3"])
    ap.add_argument("--directions", type=int, default=4)
    ap.add_argument("--voxels", type=int, default=4)
    ap.add_argument("--h", type=float, default=1e-6)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    worst, kinks, smooth_total = 0.0, 0, 0
    for name in args.presets:
        preset = preset_with_steps(load_preset(name), args.steps)
        for mname in args.morphologies:
            m = load_morphology(mname)
            for ph in args.phases:
                rng = np.random.default_rng(args.seed)
                phase = rng.random(m.shape) if ph == "random" else np.full(m.shape, float(ph))
                r = gradcheck(preset, m, phase, rng, directions=args.directions,
                              voxels=args.voxels, h=args.h)
                row = {"preset": name, "morphology": mname, "phase": ph,
                       "max_rel_error": r["max_rel_error"],
                       "max_rel_error_all": r["max_rel_error_all"],
                       "smooth_checks": r["smooth_checks"],
                       "checked_at_h10": sum(c["h_used"] != r["h"] for c in r["checks"]),
                       "non_smooth": [{"kind": r["checks"][k]["kind"],
                                       "voxel": r["checks"][k].get("voxel"),
                                       "rel_error": r["checks"][k]["rel_error"],
                                       "autodiff": r["checks"][k]["autodiff"],
                                       "kink_gap": r["checks"][k]["kink_gap"],
                                       "scale_spread": r["checks"][k]["scale_spread"],
                                       "one_sided": r["checks"][k]["one_sided"]}
                                      for k in r["non_smooth"]]}
                smooth = [c for k, c in enumerate(r["checks"]) if k not in r["non_smooth"]]
                if smooth:               # the check that sets max_rel_error, for diagnosis
                    c = max(smooth, key=lambda c: c["rel_error"])
                    row["worst_smooth_check"] = {
                        k: c.get(k) for k in ("kind", "voxel", "rel_error", "autodiff",
                                              "finite_difference", "kink_gap", "scale_spread",
                                              "h_used", "one_sided")}
                print(json.dumps(row), flush=True)
                if r["max_rel_error"] is not None:
                    worst = max(worst, r["max_rel_error"])
                kinks += len(r["non_smooth"])
                smooth_total += r["smooth_checks"]
    print(json.dumps({"steps": args.steps, "worst_smooth": worst, "smooth": smooth_total,
                      "non_smooth": kinks}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
