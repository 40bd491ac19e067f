"""NEAT on XOR over many seeds (Stanley & Miikkulainen 2002, sec. 4.1).

The NEAT paper reports 32 generations (4,755 evaluations) on average over 100 runs, with no
failure; neat-python 2.0's example needs about 93 generations and fails 4/100.
Usage: python benchmarks/bench_xor.py [--seeds 100] [--max-generations 300] [--workers 1]
       [--set key=value ...] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from concurrent.futures import ProcessPoolExecutor


def _run(args):
    seed, overrides, max_gen = args
    from evolution.neat.xor import run_xor, xor_config
    return run_xor(seed, xor_config(**overrides), max_gen)


def summarise(results: list[dict]) -> dict:
    ok = [r for r in results if r["solved"]]
    gens = [r["generations"] for r in ok]
    evals = [r["evaluations"] for r in ok]
    return {
        "runs": len(results), "solved": len(ok), "fraction_solved": len(ok) / len(results),
        "mean_generations": statistics.mean(gens) if gens else None,
        "median_generations": statistics.median(gens) if gens else None,
        "max_generations": max(gens) if gens else None,
        "mean_evaluations": statistics.mean(evals) if evals else None,
        "median_evaluations": statistics.median(evals) if evals else None,
        "mean_hidden_nodes": statistics.mean(r["hidden"] for r in ok) if ok else None,
        "mean_connections": statistics.mean(r["connections"] for r in ok) if ok else None,
    }


def main(argv=None) -> dict:
    from taichi_softbot.dataconf import parse_override
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--max-generations", type=int, default=300)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a key of configs/neat/xor.yaml")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    overrides = {}
    for text in args.set:
        path, value = parse_override(text)
        overrides[".".join(path)] = value
    jobs = [(s, overrides, args.max_generations)
            for s in range(args.first_seed, args.first_seed + args.seeds)]
    t = time.perf_counter()
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as ex:
            results = list(ex.map(_run, jobs))
    else:
        results = [_run(j) for j in jobs]
    summary = summarise(results)
    summary["overrides"] = overrides
    summary["wall_s"] = time.perf_counter() - t
    print(json.dumps(summary, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": summary, "runs": results}, fh, indent=2)
    return summary


if __name__ == "__main__":
    main()
