"""MPM engine against the mass-spring lattice and beam theory on the `physical` preset.

    python benchmarks/bench_mpm.py            # beam sag + first mode, actuated blocks, cost
    python benchmarks/bench_mpm.py --quick    # beam only
    python benchmarks/bench_mpm.py --tape     # ti.ad.Tape gradient vs finite difference
    python benchmarks/bench_mpm.py --ppa 3    # 27 particles per voxel
    python benchmarks/bench_mpm.py --gpv 2    # grid spacing L / 2 (1 particle per cell at ppa 2)

Prints one line per figure and a JSON object at the end. Wall times of the two engines are
measured in the same process, one after the other (quote the ratio; the machine is shared).
The actuated blocks run MPM twice: with the preset's nu 0.35 and with the lattice's own 0.25.
"""
import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_mpm import batch_of, fit_ringing, timoshenko  # noqa: E402

from taichi_softbot import Morphology, Simulator, backend, load_preset  # noqa: E402
from taichi_softbot.engines.mpm import MPMEngine  # noqa: E402


def simulator(p, name, ppa, gpv):
    sim = Simulator(p, engine=name)
    if name == "mpm":
        sim.engine_cls = lambda pr, B, c: MPMEngine(pr, B, c, particles_per_axis=ppa,
                                                    grid_per_voxel=gpv)
    return sim


def timed_run(sim, morphs, phases):
    """Result, wall seconds and CPU seconds of this process for one Simulator.run."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = sim.run(morphs, phases)
    return res, time.perf_counter() - t0, time.process_time() - c0


def beam(ppa, gpv, out):
    p = load_preset("physical").replace(settle_time=0.0, duration=0.1, global_damping=0.003,
                                        sample_interval=0.0005)
    m = Morphology.block(material=1)
    ph = np.zeros((1,) + m.shape)
    sag_th, f_th = timoshenko(0.185, 0.19, p.youngs_modulus, p.poisson_ratio, p.density,
                              p.gravity, 0.08, 0.08)
    sag_th25, f_th25 = timoshenko(0.185, 0.19, p.youngs_modulus, 0.25, p.density, p.gravity,
                                  0.08, 0.08)
    row = {"timoshenko_nu035": {"sag_mm": sag_th * 1e3, "f_hz": f_th},
           "timoshenko_nu025": {"sag_mm": sag_th25 * 1e3, "f_hz": f_th25}}
    for name in ("mass_spring", "mpm"):
        sim = simulator(p, name, ppa, gpv)
        res, wall, cpu = timed_run(sim, [m], ph)
        _, wall2, cpu2 = timed_run(sim, [m], ph)         # again: compiled, fields allocated
        zs, f = fit_ringing(res.trace[0])
        row[name] = {"sag_mm": (0.04 - zs) * 1e3, "f_hz": f, "dt": res.dt, "steps": res.steps,
                     "wall_s": wall, "cpu_s": cpu, "wall_per_sim_s": wall / p.total_time,
                     "rerun_wall_s": wall2, "rerun_cpu_s": cpu2,
                     "rerun_wall_per_sim_s": wall2 / p.total_time}
        print(f"beam {name}: sag {row[name]['sag_mm']:.4f} mm, first mode {f:.2f} Hz, "
              f"dt {res.dt:.4g} s, {res.steps} steps, {wall:.1f} s wall, {cpu:.1f} s CPU; "
              f"rerun (no compile) {wall2:.1f} s wall, {cpu2:.1f} s CPU")
    row["cost_ratio"] = row["mpm"]["wall_s"] / row["mass_spring"]["wall_s"]
    row["rerun_cost_ratio"] = row["mpm"]["rerun_wall_s"] / row["mass_spring"]["rerun_wall_s"]
    print(f"beam cost per simulated second: mass_spring {row['mass_spring']['wall_per_sim_s']:.1f}"
          f" s/s, mpm {row['mpm']['wall_per_sim_s']:.1f} s/s, ratio {row['cost_ratio']:.1f}; "
          f"without compilation {row['mass_spring']['rerun_wall_per_sim_s']:.1f} and "
          f"{row['mpm']['rerun_wall_per_sim_s']:.1f} s/s, ratio {row['rerun_cost_ratio']:.1f}")
    print(f"beam Timoshenko (nu 0.35): sag {sag_th * 1e3:.4f} mm, Rayleigh {f_th:.2f} Hz; "
          f"(nu 0.25): {sag_th25 * 1e3:.4f} mm, {f_th25:.2f} Hz")
    out["beam"] = row


def actuated(ppa, gpv, out):
    p = load_preset("physical").replace(duration=0.25)
    full = Morphology.with_shell(name="full")
    core = np.full((18, 6, 6), 1, np.uint8)
    core[:, :, :3] = 3
    bi = Morphology.with_shell(core, name="bimorph")
    ph = np.zeros((2,) + full.shape)
    row = {}
    for name, nu in (("mass_spring", 0.35), ("mpm", 0.35), ("mpm", 0.25)):
        key = name if name == "mass_spring" else f"mpm_nu{round(nu * 100):03d}"
        pn = p.replace(poisson_ratio=nu)
        res, wall, cpu = timed_run(simulator(pn, name, ppa, gpv), [full, bi], ph)
        r = {"wall_s": wall, "cpu_s": cpu, "wall_per_sim_s": wall / p.total_time,
             "steps": res.steps, "dt": res.dt, "status": res.status}
        for b, nm in enumerate(("full", "bimorph")):
            tr = res.trace[b]
            r[nm] = {"p2p_x_mm": float(np.ptp(tr[:, 1])) * 1e3,
                     "p2p_z_mm": float(np.ptp(tr[:, 3])) * 1e3}
        row[key] = r
        print(f"actuated {key}: full core p2p x {r['full']['p2p_x_mm']:.2f} mm, "
              f"p2p z {r['full']['p2p_z_mm']:.3f} mm; lower-half bimorph p2p z "
              f"{r['bimorph']['p2p_z_mm']:.2f} mm, p2p x {r['bimorph']['p2p_x_mm']:.2f} mm; "
              f"{res.steps} steps, {wall:.1f} s wall, {cpu:.1f} s CPU (B = 2)")
    lat = row["mass_spring"]
    for key in ("mpm_nu035", "mpm_nu025"):
        r = row[key]
        r["vs_lattice"] = {nm: {q: r[nm][q] / lat[nm][q] - 1 for q in ("p2p_x_mm", "p2p_z_mm")}
                           for nm in ("full", "bimorph")}
        r["cost_ratio"] = r["wall_s"] / lat["wall_s"]
        vs = r["vs_lattice"]
        print(f"actuated {key} vs lattice: bimorph p2p z {vs['bimorph']['p2p_z_mm']:+.1%}, "
              f"full core p2p x {vs['full']['p2p_x_mm']:+.1%}; cost "
              f"{r['wall_per_sim_s']:.1f} vs {lat['wall_per_sim_s']:.1f} s/s = "
              f"{r['cost_ratio']:.1f}x")
    out["actuated"] = row


def tape(out):
    import taichi as ti

    p = load_preset("physical").replace(settle_time=0.0, gravity=0.0, youngs_modulus=5e5,
                                        actuation_period=0.002)
    backend.init("cpu", p.precision)
    mats = np.full((1, 3, 2, 2), 3)
    batch = batch_of(mats, phases=np.full(mats.shape, 0.1))
    steps, h = 30, 1e-3
    eng = MPMEngine(p, 1, (3, 2, 2), tape_steps=steps, margin=2)

    def tip(scale):
        eng.reset(batch)
        eng.pact.from_numpy(eng.pact.to_numpy() * scale)
        eng.advance(steps)
        eng.loss[None] = 0.0
        eng.tip_loss(0)
        return eng.loss[None]

    t0 = time.perf_counter()
    eng.reset(batch)
    with ti.ad.Tape(loss=eng.loss):
        eng.advance(steps)
        eng.tip_loss(0)
    g = float((eng.pact.to_numpy() * eng.pact.grad.to_numpy()).sum())
    fd = (tip(1 + h) - tip(1 - h)) / (2 * h)
    out["tape"] = {"grad": g, "fd": fd, "rel_err": abs(g - fd) / abs(fd),
                   "wall_s": time.perf_counter() - t0}
    print(f"tape: d(tip x)/d(drive scale) {g:.6e} vs finite difference {fd:.6e}")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--tape", action="store_true")
    ap.add_argument("--ppa", type=int, default=2, help="particles per voxel edge (default 2)")
    ap.add_argument("--gpv", type=int, default=1, help="grid cells per voxel edge (default 1)")
    args = ap.parse_args(argv)
    out = {"particles_per_axis": args.ppa, "grid_per_voxel": args.gpv,
           "load_average": os.getloadavg()}
    if args.tape:
        tape(out)
    else:
        beam(args.ppa, args.gpv, out)
        if not args.quick:
            actuated(args.ppa, args.gpv, out)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
