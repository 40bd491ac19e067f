"""What a new engine costs before its first step: kernel compilation, the offline cache and the
engines shared by the Simulators of a process.

    python benchmarks/bench_compile.py [--preset paper] [--batch 2] [--json]

Times the first call of a Simulator (a new engine: its kernels compiled, or loaded from Taichi's
offline cache when an earlier process compiled them), a second Simulator of the same preset and
batch shape (the process's shared engine: nothing compiled), and a Simulator of the preset with
one number changed (its constants are compiled into the kernels: a new engine). Run it twice
to see the offline cache; TI_OFFLINE_CACHE_FILE_PATH=DIR points the cache at a fresh folder
for a cold start. Then the first gradient of the same batch (its adjoint engine: the
reverse-mode kernels compiled). Prints one JSON object with --json.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def measure(preset: str = "paper", batch: int = 2) -> dict:
    import taichi as ti

    from taichi_softbot import Simulator, backend, grad
    from taichi_softbot.morphology import Morphology
    from taichi_softbot.preset import load_preset

    backend.init("cpu", "f64")
    prog = ti.lang.impl.get_runtime().prog
    r = np.random.default_rng(7)
    m = Morphology(np.where(r.random((6, 3, 3)) < 0.5, 3, 1).astype(np.uint8), name="6x3x3")
    p = load_preset(preset)
    phases = np.zeros((batch,) + m.shape)
    out = {"preset": preset, "batch": batch, "morphology": m.name}
    # the third case: the first nonzero of these numbers changed by one part in 1e9 (the same
    # physics, other constants)
    name = next(k for k in ("youngs_modulus", "bond_damping", "voxel_size")
                if getattr(p, k, 0))
    out["changed"] = name
    changed = p.replace(**{name: getattr(p, name) * (1 + 1e-9)})
    for label, q in (("new_engine", p), ("same_preset_new_simulator", p),
                     ("one_constant_changed", changed)):
        c0, t0 = prog.get_total_compilation_time(), time.perf_counter()
        Simulator(q).run([m] * batch, phases)
        out[label] = {"wall_s": round(time.perf_counter() - t0, 3),
                      "compile_s": round(prog.get_total_compilation_time() - c0, 3)}
    c0, t0 = prog.get_total_compilation_time(), time.perf_counter()
    grad.value_and_grad(p, [m] * batch, phases)
    out["first_gradient"] = {"wall_s": round(time.perf_counter() - t0, 3),
                             "compile_s": round(prog.get_total_compilation_time() - c0, 3)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.batch < 1:
        print("error: --batch must be >= 1", file=sys.stderr)
        return 2
    from taichi_softbot.errors import SoftbotError
    try:
        res = measure(args.preset, args.batch)
    except SoftbotError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
