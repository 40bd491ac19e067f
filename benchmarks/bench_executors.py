"""Executors compared: generation time, Dask's overhead, CPU cost per simulated second.

    python benchmarks/bench_executors.py [--repeats 5] [--workers 2] [--json FILE] [--quick]

1. Generation time, `physical` preset shortened to 2000 steps (no settle), 8 controllers x the
   3 authors' SAMs: `local` (one process, all cores), `processes` and a local Dask cluster
   (`--workers` each, cores shared out).
2. Dask overhead, `paper` preset, 50 controllers x 9 SAMs (the authors' 3, three times).
   Direct: a generation's wall time less the longest time one of its slices spent inside
   its worker function (the rest is sending phases, scheduling, returning results), as a
   fraction of the generation time. Ratios: t(dask, N) / t(processes, N) - 1 (same parallel
   work, other transport) and t(dask, 1 worker) / t(local) - 1.
3. CPU seconds per simulated second of one 20x8x8 SAM (catheter_2, physical preset, one
   Taichi thread), alone (B=1) and amortised over a batch of B=50, next to Voxelyze's 40-60 s.

Generations of different executors are interleaved (a, b, c, b, c, a, ...) so that the load
of a shared machine falls on all of them alike; figures are medians; the load average is
printed with each section. Every generation uses fresh phases (no cached result can be reused).
"simulation CPU" is the CPU time of the simulating processes (the workers' own count for
pools, this process's for `local`): on a loaded machine it is steadier than wall time.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evolution.evaluate import EvaluationTask                      # noqa: E402
from evolution.executor_processes import available_cores           # noqa: E402
from evolution.executors import make_executor                      # noqa: E402
from taichi_softbot import Simulator, load_morphology, load_set    # noqa: E402
from taichi_softbot.preset import load_preset                      # noqa: E402

VOXELYZE_CPU_PER_SIM_S = (40.0, 60.0)   # s of CPU per simulated second, one core (project notes)


def load() -> str:
    return "load average %.2f %.2f %.2f" % os.getloadavg()


def physical_steps(steps: int):
    """The physical preset without settling, for `steps` time steps of its own dt."""
    base = load_preset("physical").replace(settle_time=0.0, duration=1e-4)
    probe = Simulator(base, threads=1).run(load_morphology("catheter_2"),
                                           np.zeros((20, 8, 8)))
    return base.replace(duration=steps * probe.dt, sample_interval=steps * probe.dt / 4), \
        probe.dt


def time_generations(executors: dict, make_task, repeats: int) -> dict:
    """Median wall time of one `evaluate` per executor, after one warm-up generation each
    (worker start, compile). Generations are interleaved across executors, in an order that
    rotates every round. For pools, also the median overhead: the generation's wall time less
    the longest time a slice spent inside its worker (sending, scheduling, collecting)."""
    names = list(executors)
    times = {k: [] for k in names}
    over = {k: [] for k in names}
    cpu = {k: [] for k in names}    # CPU seconds of the simulation (all workers together)
    for r in range(repeats + 1):
        for name in names[r % len(names):] + names[:r % len(names)]:
            ex = executors[name]
            task = make_task(r)
            logged = len(getattr(ex, "log", []))
            t0, c0 = time.perf_counter(), time.process_time()
            res = ex.evaluate(task)
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            assert len(res.fitness) == task.n_controllers
            slices = getattr(ex, "log", [])[logged:]
            if r > 0:
                times[name].append(dt)
                cpu[name].append(sum(i["worker_cpu_s"] for i in slices) if slices else dc)
                if slices:
                    over[name].append(dt - max(i["worker_s"] for i in slices))
    out = {}
    for k in names:
        out[k] = {"median_s": statistics.median(times[k]),
                  "runs_s": [round(x, 4) for x in times[k]],
                  "sim_cpu_median_s": statistics.median(cpu[k])}
        if over[k]:
            out[k]["overhead_median_s"] = statistics.median(over[k])
            out[k]["overhead_fraction"] = statistics.median(
                [o / t for o, t in zip(over[k], times[k])])
    return out


def task_maker(preset, morphologies, controllers: int, seed: int):
    def make(r):
        rng = np.random.default_rng([seed, r])
        M = len(morphologies)
        return EvaluationTask(rng.uniform(-1, 1, size=(controllers, M, 20, 8, 8)),
                              morphologies, preset)
    return make


def bench_cpu_cost(steps: int, repeats: int, batches=(1, 50)) -> dict:
    """CPU seconds (this process, all threads) per simulated second per morphology."""
    preset, dt = physical_steps(steps)
    m = load_morphology("catheter_2")
    sim = Simulator(preset, threads=1)
    out = {"morphology": "catheter_2", "voxels": int(m.filled.sum()), "steps": steps, "dt_s": dt,
           "threads": 1, "load_before": load()}
    for B in batches:
        rng = np.random.default_rng(B)
        sim.run([m] * B, rng.uniform(-1, 1, size=(B, 20, 8, 8)))          # compile, warm up
        costs = []
        for _ in range(repeats):
            ph = rng.uniform(-1, 1, size=(B, 20, 8, 8))
            c0 = time.process_time()
            res = sim.run([m] * B, ph)
            cpu = time.process_time() - c0
            costs.append(cpu / (res.steps * res.dt) / B)
        med = statistics.median(costs)
        out[f"B{B}"] = {"cpu_s_per_sim_s": med,
                        "cheaper_than_voxelyze": [v / med for v in VOXELYZE_CPU_PER_SIM_S]}
    out["load_after"] = load()
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--quick", action="store_true", help="small sizes, to check the script")
    ap.add_argument("--json", metavar="FILE", help="also write the figures to FILE")
    ap.add_argument("--only", default="cpu,physical,paper",
                    help="comma-separated sections to run: cpu, physical, paper")
    a = ap.parse_args(argv)
    only = set(a.only.split(","))
    if a.quick:
        a.repeats, a.steps = 1, 200
    res = {"cores": available_cores(), "workers": a.workers, "repeats": a.repeats}

    if "cpu" in only:   # first, while this process's Taichi runtime has one thread
        report_cpu_cost(res, a)
    if only & {"physical", "paper"}:
        compare_executors(res, a, only)
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    print(json.dumps(res))
    return res


def report_cpu_cost(res: dict, a) -> None:
    res["cpu_cost"] = cc = bench_cpu_cost(a.steps, a.repeats, (1, 5) if a.quick else (1, 50))
    print(f"[cpu cost] {cc['morphology']} ({cc['voxels']} voxels), physical preset, "
          f"{cc['steps']} steps of {cc['dt_s']:.3e} s, 1 thread; {cc['load_before']}")
    for k in [k for k in cc if k.startswith("B")]:
        lo, hi = cc[k]["cheaper_than_voxelyze"]
        print(f"  {k:>4}: {cc[k]['cpu_s_per_sim_s']:.3f} CPU-s per simulated s per morphology "
              f"(Voxelyze 40-60: {lo:.0f}-{hi:.0f}x cheaper)")


def compare_executors(res: dict, a, only: set) -> None:
    N = a.workers
    authors = load_set("authors")
    local = make_executor("local")
    procs = make_executor("processes", options={"workers": N})
    dask_n = make_executor("dask", options={"workers": N})
    dask_1 = make_executor("dask", options={"workers": 1})
    try:
        if "physical" in only:
            physical_times(res, a, authors, local, procs, dask_n)
        if "paper" in only:
            paper_overhead(res, a, authors, local, procs, dask_n, dask_1)
    finally:
        for ex in (local, procs, dask_n, dask_1):
            ex.close()


def physical_times(res, a, authors, local, procs, dask_n) -> None:
    N = a.workers
    preset, _ = physical_steps(a.steps)
    C = 4 if a.quick else 8
    before = load()
    gen = time_generations({"local": local, f"processes-{N}": procs, f"dask-{N}": dask_n},
                           task_maker(preset, authors, C, 1), a.repeats)
    res["physical"] = {"steps": a.steps, "controllers": C, "sams": len(authors),
                       "load_before": before, "load_after": load(), **gen}
    print(f"[physical, {a.steps} steps, {C} x {len(authors)} pairs] generation time, "
          f"median of {a.repeats}; {before}")
    for k, v in gen.items():
        extra = (f", overhead {v['overhead_median_s']:.3f} s" if "overhead_median_s" in v
                 else "")
        print(f"  {k:>12}: {v['median_s']:.3f} s   "
              f"(x{gen['local']['median_s'] / v['median_s']:.2f} vs local{extra}; "
              f"simulation CPU {v['sim_cpu_median_s']:.2f} s)")


def paper_overhead(res, a, authors, local, procs, dask_n, dask_1) -> None:
    N = a.workers
    C, sams = (10, authors) if a.quick else (50, authors * 3)
    before = load()
    gen = time_generations({"local": local, f"processes-{N}": procs, f"dask-{N}": dask_n,
                            "dask-1": dask_1},
                           task_maker(load_preset("paper"), sams, C, 2), a.repeats)
    over_n = gen[f"dask-{N}"]["median_s"] / gen[f"processes-{N}"]["median_s"] - 1
    over_1 = gen["dask-1"]["median_s"] / gen["local"]["median_s"] - 1
    res["paper_overhead"] = {"controllers": C, "sams": len(sams), "load_before": before,
                             "load_after": load(), **gen,
                             f"overhead_dask{N}_vs_processes{N}": over_n,
                             "overhead_dask1_vs_local": over_1}
    print(f"[paper, {C} x {len(sams)} pairs] generation time, median of {a.repeats}; "
          f"{before}")
    for k, v in gen.items():
        extra = (f"   overhead {v['overhead_median_s']:.3f} s "
                 f"({v['overhead_fraction'] * 100:.1f}% of the generation)"
                 if "overhead_median_s" in v else "")
        print(f"  {k:>12}: {v['median_s']:.3f} s{extra}; simulation CPU "
              f"{v['sim_cpu_median_s']:.2f} s")
    print(f"  Dask overhead: dask-{N} vs processes-{N} {over_n * 100:+.1f}%, "
          f"dask-1 vs local {over_1 * 100:+.1f}% (target < 10%)")


if __name__ == "__main__":
    main()
