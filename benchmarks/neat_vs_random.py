"""Compare a finished run's best fitness with random phase vectors on the same morphologies.

    python benchmarks/neat_vs_random.py RUN_DIR [--samples 1000] [--json]

Random controllers are one phase vector for all morphologies, U(-2 pi, 2 pi) per voxel (the
SGA's initial distribution), scored with the run's preset, metric and aggregation.
"""
import argparse
import csv
import json
from pathlib import Path

import numpy as np
import yaml

from taichi_softbot import Simulator, load_set
from taichi_softbot.metrics import aggregate
from taichi_softbot.preset import load_preset, preset_from_dict

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run_dir")
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    run = Path(a.run_dir)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    base = load_preset(cfg["run"]["preset"])
    over = cfg.get("preset_overrides") or {}
    preset = preset_from_dict({**base.to_dict(), **over}, name=base.name) if over else base
    morphs = load_set(cfg["run"]["sams"])
    rng = np.random.default_rng(a.seed)
    sim = Simulator(preset)
    fits = []
    for start in range(0, a.samples, 50):
        n = min(50, a.samples - start)
        ph = rng.uniform(-2 * np.pi, 2 * np.pi, (n,) + morphs[0].shape)
        pairs = np.repeat(ph, len(morphs), axis=0)
        res = sim.run(morphs * n, pairs)
        fits.append(aggregate(res.fitness(cfg["run"]["metric"]), len(morphs),
                              cfg["run"].get("aggregate", "mean")))
    rand = np.concatenate(fits)
    hist = list(csv.DictReader(open(run / "history.csv")))
    out = {"run": str(run), "generations": len(hist),
           "best_so_far_mm": float(hist[-1]["best_so_far"]) * 1e3,
           "first_generation_best_mm": float(hist[0]["best"]) * 1e3,
           "random_samples": int(rand.size), "random_mean_mm": float(np.nanmean(rand)) * 1e3,
           "random_max_mm": float(np.nanmax(rand)) * 1e3,
           "random_std_mm": float(np.nanstd(rand)) * 1e3}
    if not a.json:
        for k, v in out.items():
            print(f"{k}: {v:.4f}" if isinstance(v, float) else f"{k}: {v}")
    print(json.dumps(out))
