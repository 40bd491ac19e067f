"""Simulator throughput: voxel-steps per second and the paper's per-generation batch time.

Voxel-steps = filled voxels of every pair x steps, per second of wall time, measured after a
warm-up run (compilation excluded); medians of `repeats` runs. Whole runs (`Simulator.run`:
the lattices' set-up, then the steps) and the stepping alone (`engine.advance`, what a long
run tends to) are reported apart. The machine's load average is reported with the figures
since timings on shared machines are noisy.
"""
from __future__ import annotations

import os
import platform
import time

import numpy as np


def stepped(preset, dt: float, steps: int):
    """`preset` with the settle phase dropped, time step dt and a duration and trace interval
    such that exactly `steps` steps run: the engines stop at the last trace sample, so the
    interval puts it at the last step (a sample after step 1 and one after step `steps`)."""
    from .engines.base import sample_times

    p = preset.replace(settle_time=0.0, dt=float(dt), duration=(steps - 0.5) * dt,
                       sample_interval=(steps - 1) * dt * (1 - 1e-9))
    n, samples = sample_times(p.dt, p.total_time, p.sample_interval)
    assert samples[-1] == steps == n, (samples, n, steps)
    return p


def _stepping(preset, morphs, phases, steps: int, repeats: int = 1, arch: str = "cpu"):
    """(median wall seconds of `steps` steps of the batch, dt): the engine's stepping only,
    after loading the batch and a 2-step warm-up (compile); lattice set-up excluded. An engine
    that is not stepped by hand (the GPU layout) is timed over whole runs instead."""
    from .simulator import Simulator

    distinct = list({id(m): m for m in morphs}.values())      # the step of the whole batch
    dt = Simulator(preset, arch=arch).time_step(distinct)
    sim = Simulator(stepped(preset, dt, steps), arch=arch)
    eng = sim.engine_for(len(morphs), morphs[0].shape)
    if not hasattr(eng, "advance"):
        return _timed(sim, morphs, phases, repeats)[0], dt
    eng.reset(sim.prepare(morphs, phases))
    eng.advance(2)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        eng.advance(steps)
        walls.append(time.perf_counter() - t0)
    return float(np.median(walls)), dt


def _timed(sim, morphs, phases, repeats):
    sim.run(morphs, phases)  # warm-up: compile and allocate
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = sim.run(morphs, phases)
        walls.append(time.perf_counter() - t0)
    return float(np.median(walls)), res


def run_bench(arch: str = "cpu", quick: bool = False, repeats: int = 3,
              batch_sizes=(1, 50, 450), seed: int = 0) -> dict:
    from .errors import SoftbotError
    from .library import load_set
    from .preset import load_preset
    from .simulator import Simulator

    if repeats < 1:
        raise SoftbotError(f"repeats must be >= 1, got {repeats}")
    rng = np.random.default_rng(seed)
    authors = load_set("authors")
    out: dict = {"arch": arch, "quick": quick, "repeats": repeats,
                 "machine": {"cpus": os.cpu_count(), "processor": platform.processor(),
                             "load_before": list(os.getloadavg())}}

    physical = load_preset("physical")
    steps_wanted = 200 if quick else 1000
    sim = Simulator(physical, arch=arch)
    dt = sim.time_step(authors[:1])
    # the settle phase is dropped: the measured steps all run with the drive on
    phys = stepped(physical, dt, steps_wanted)
    sim = Simulator(phys, arch=arch)
    vps, walls, stepping = {}, {}, {}
    for b in batch_sizes:
        morphs = [authors[i % len(authors)] for i in range(b)]
        phases = rng.uniform(0, 1, (b,) + authors[0].shape)
        voxel_steps = sum(m.n_voxels for m in morphs) * steps_wanted
        # whole runs (Simulator.run: the lattices' set-up in numpy, then the steps)
        wall, res = _timed(sim, morphs, phases, repeats)
        vps[str(b)] = voxel_steps / wall
        walls[str(b)] = wall
        # the stepping alone (what a longer run tends to; set-up excluded)
        stepping[str(b)] = voxel_steps / _stepping(physical, morphs, phases, steps_wanted,
                                                   repeats, arch)[0]
    out["physical"] = {"dt": dt, "steps": res.steps, "engine": phys.engine,
                       "precision": phys.precision}
    out["voxel_steps_per_s"] = vps
    out["physical_wall_s"] = walls
    out["stepping_voxel_steps_per_s"] = stepping

    out["refinement"] = refinement_cost(arch, steps=50 if quick else 200)
    out["volumetric"] = volumetric_cost(arch, steps=50 if quick else 500,
                                        batch=8 if quick else 50, repeats=repeats)

    paper = load_preset("paper")
    sim = Simulator(paper, arch=arch)
    morphs = [authors[i % len(authors)] for i in range(9)] * 50   # 50 controllers x 9 SAMs
    phases = rng.uniform(-2 * np.pi, 2 * np.pi, (450,) + authors[0].shape)
    wall, res = _timed(sim, morphs, phases, repeats)
    out["paper_batch_450_s"] = wall
    out["paper"] = {"steps": res.steps, "dt": res.dt, "engine": paper.engine,
                    "voxel_steps_per_s": sum(m.n_voxels for m in morphs) * res.steps / wall,
                    "failed": int((~res.ok).sum())}
    out["machine"]["load_after"] = list(os.getloadavg())
    return out


def refinement_cost(arch: str = "cpu", steps: int = 200, ns=(1, 2), batch: int = 1) -> dict:
    """Wall seconds per simulated second of the physical preset on one authors' SAM
    (catheter_2, `batch` copies) at nodes_per_edge `ns` and the preset's default: the cost of
    the default refinement against n = 1 (per step: n^3 nodes; steps: dt ~ 1/n, or 1/n^2 where
    the material dashpots set it). The stepping alone, after set-up and compile."""
    from .library import load_set
    from .preset import load_preset

    m = load_set("authors")[1]
    physical = load_preset("physical")
    default = int(physical.nodes_per_edge)
    phases = np.full((batch,) + m.shape, 0.25)
    per = {}
    for n in sorted({1, default, *ns}):
        p = physical.replace(nodes_per_edge=n)
        wall, dt = _stepping(p, [m] * batch, phases, steps, 1, arch)
        per[str(n)] = {"dt": dt, "steps": steps, "wall_s": wall,
                       "wall_s_per_simulated_s": wall / (steps * dt)}
    return {"morphology": m.name, "batch": batch, "default_nodes_per_edge": default,
            "per_n": per, "default_vs_n1": per[str(default)]["wall_s_per_simulated_s"]
            / per["1"]["wall_s_per_simulated_s"],
            "vs_n1": {n: v["wall_s_per_simulated_s"] / per["1"]["wall_s_per_simulated_s"]
                      for n, v in per.items()}}


def volumetric_cost(arch: str = "cpu", steps: int = 200, batch: int = 50,
                    repeats: int = 3) -> dict:
    """What the lattice's volumetric term (preset volumetric_stiffness) costs on the physical
    preset: voxel-steps per second and wall seconds per simulated second without and with it
    (`batch` pairs of the three authors' SAMs, random phases; the stepping alone, median of
    `repeats`); with it a step does more and dt is smaller (stable_dt: the bulk modulus
    ratio, 1.67 at nu 0.35)."""
    from .library import load_set
    from .preset import load_preset

    authors = load_set("authors")
    morphs = [authors[i % len(authors)] for i in range(batch)]
    phases = np.random.default_rng(0).uniform(0, 1, (batch,) + authors[0].shape)
    per = {}
    for vol in (False, True):
        p = load_preset("physical").replace(volumetric_stiffness=vol)
        wall, dt = _stepping(p, morphs, phases, steps, repeats, arch)
        per["on" if vol else "off"] = {
            "dt": dt, "steps": steps, "wall_s": wall,
            "voxel_steps_per_s": sum(m.n_voxels for m in morphs) * steps / wall,
            "wall_s_per_simulated_s": wall / (steps * dt)}
    on, off = per["on"], per["off"]
    return {"batch": batch, "per_mode": per,
            "throughput_ratio": on["voxel_steps_per_s"] / off["voxel_steps_per_s"],
            "cost_ratio": on["wall_s_per_simulated_s"] / off["wall_s_per_simulated_s"]}


def format_bench(res: dict) -> str:
    lines = [f"arch {res['arch']}, {res['machine']['cpus']} CPUs, load average before "
             f"{res['machine']['load_before'][0]:.2f}, after {res['machine']['load_after'][0]:.2f}"]
    ph = res["physical"]
    lines.append(f"physical preset ({ph['engine']}, {ph['precision']}, dt {ph['dt']:.3g} s, "
                 f"{ph['steps']} steps):")
    for b, v in res["voxel_steps_per_s"].items():
        lines.append(f"  batch {b:>4}: {v:.3g} voxel-steps/s whole runs "
                     f"({res['physical_wall_s'][b]:.3f} s), "
                     f"{res['stepping_voxel_steps_per_s'][b]:.3g} stepping alone")
    rf = res.get("refinement")
    if rf:
        costs = ", ".join(f"n = {n}: {v['wall_s_per_simulated_s']:.3g} s" for n, v in
                          rf["per_n"].items())
        lines.append(f"refinement ({rf['morphology']}, wall s per simulated s): {costs}; "
                     f"default n = {rf['default_nodes_per_edge']} costs "
                     f"{rf['default_vs_n1']:.3g}x n = 1")
    vc = res.get("volumetric")
    if vc:
        lines.append(f"volumetric term (batch {vc['batch']}): "
                     f"{vc['per_mode']['on']['voxel_steps_per_s']:.3g} voxel-steps/s with it, "
                     f"{vc['throughput_ratio']:.2f}x without; dt "
                     f"{vc['per_mode']['on']['dt']:.3g} s against "
                     f"{vc['per_mode']['off']['dt']:.3g} s; {vc['cost_ratio']:.2f}x the wall "
                     f"time per simulated second")
    pp = res["paper"]
    lines.append(f"paper preset ({pp['engine']}, {pp['steps']} steps): 450 pairs in "
                 f"{res['paper_batch_450_s']:.3f} s ({pp['voxel_steps_per_s']:.3g} voxel-steps/s)")
    return "\n".join(lines)
