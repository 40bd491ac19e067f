"""Simulator throughput: prints the figures, then one JSON line (only the JSON with --json).

    python benchmarks/bench_simulator.py [--json] [--quick] [--arch cpu]
"""
import argparse
import json

from taichi_softbot.bench import format_bench, run_bench

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    res = run_bench(arch=a.arch, quick=a.quick, repeats=a.repeats)
    if not a.json:
        print(format_bench(res))
    print(json.dumps(res))
