"""Vectorised CPPN vs neat-python 2.0's FeedForwardNetwork on the 1280 voxel queries.

Evolves CPPN genomes with the paper's settings (FD dictionary), builds the same networks in
neat-python (identical weights and connection order), checks that both give the same outputs
and times one full query (1280 points: x 0..19, y 0..7, z 0..7, material) each way.
Prints JSON. Usage: python benchmarks/bench_cppn.py [--genomes 20] [--generations 40] [--json F]
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def voxel_queries(material: float = 3.0) -> np.ndarray:
    x, y, z = np.meshgrid(np.arange(20), np.arange(8), np.arange(8), indexing="ij")
    X = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1).astype(np.float64)
    return np.concatenate([X, np.full((len(X), 1), material)], axis=1)


def best_time(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


def _compare(g, cfg, npc, X) -> dict:
    """Outputs and timings of one genome, ours vs neat-python's FeedForwardNetwork."""
    import neat
    from evolution.neat.cppn import FeedForwardCPPN
    from evolution.neat.interop import to_neat_python
    ng, _ = to_neat_python(g, cfg, npc)
    ref_net = neat.nn.FeedForwardNetwork.create(ng, npc)
    pts = [list(p) for p in X]
    ref = np.array([ref_net.activate(p) for p in pts])
    ours = FeedForwardCPPN.from_genome(g).activate(X)
    ok = np.isfinite(ref)
    diff = float(np.max(np.abs(ours[ok] - ref[ok]) / (1.0 + np.abs(ref[ok])))) if ok.any() else 0.0
    t_ref = best_time(lambda: [ref_net.activate(p) for p in pts], 3)
    t_ours = best_time(lambda: FeedForwardCPPN.from_genome(g).activate(X), 20)
    net = FeedForwardCPPN.from_genome(g)
    t_act = best_time(lambda: net.activate(X), 20)
    n, c = g.size()
    return {"nodes": n, "connections": c, "neat_python_s": t_ref, "ours_s": t_ours,
            "ours_activate_only_s": t_act, "speedup": t_ref / t_ours, "max_rel_diff": diff,
            "identical": bool(np.array_equal(ours[ok], ref[ok]))}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--genomes", type=int, default=20)
    ap.add_argument("--generations", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    from evolution.neat.config import NEATConfig
    from evolution.neat.interop import neat_python_config
    from evolution.neat.optimizer import NEAT

    X = voxel_queries()
    result, all_rows = {}, {}
    groups = {
        # the paper's settings (enabled_mutate_rate 0.5 keeps CPPNs small)
        "paper_settings": NEATConfig(),
        # fewer flag flips: larger, more varied networks
        "grown": NEATConfig(enabled_mutate_rate=0.05),
    }
    for gname, cfg in groups.items():
        rng = np.random.default_rng(args.seed)
        opt = NEAT(cfg, rng)
        for _ in range(args.generations):   # fitness rewarding size: grows varied topologies
            gs = opt.ask()
            opt.tell([g.size()[1] + rng.normal() for g in gs])
        genomes = sorted(opt.ask(), key=lambda g: -g.size()[1])[:args.genomes]
        all_rows[gname] = rows = [_compare(g, opt.config, neat_python_config(opt.config), X)
                                  for g in genomes]
        result[gname] = {
            "points": int(len(X)), "genomes": len(rows),
            "median_nodes": statistics.median(r["nodes"] for r in rows),
            "median_connections": statistics.median(r["connections"] for r in rows),
            "median_neat_python_ms": 1e3 * statistics.median(r["neat_python_s"] for r in rows),
            "median_ours_ms": 1e3 * statistics.median(r["ours_s"] for r in rows),
            "median_speedup": statistics.median(r["speedup"] for r in rows),
            "min_speedup": min(r["speedup"] for r in rows),
            "median_speedup_activate_only": statistics.median(
                r["neat_python_s"] / r["ours_activate_only_s"] for r in rows),
            "max_rel_diff": max(r["max_rel_diff"] for r in rows),
            "bit_identical_networks": sum(r["identical"] for r in rows),
        }
    result["note"] = ("ours_ms includes compiling the genome (from_genome); times are best of "
                      "repeats; speed-up = neat-python time / ours for the same network")
    print(json.dumps(result, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": result, "networks": all_rows}, fh, indent=2)
    return result


if __name__ == "__main__":
    main()
