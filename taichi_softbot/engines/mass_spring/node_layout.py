"""The mass_spring model in a (pair, node) parallel layout (`mass_spring_nodes`): for GPUs.

The `mass_spring` engine runs one pair per task with its steps serial inside the kernel: the
right layout for a CPU's few threads, a poor one for a GPU, where 450 pairs would be 450
threads. This engine runs the same physics - the split lattice step `LatticeAD`
(lattice_step.py: contact_pass, spring_pass, node_pass, which call the engine's own
`spring_force`, `_node_update` and `_contact_force`) - with one thread per (pair, node) or
(pair, spring) and a few kernel launches per step: contacts, springs (each spring once, from
the lattice's spring list, scattered to its two nodes), node update. The
Simulator picks it for `mass_spring` presets on a non-CPU arch (`MassSpringEngine.gpu_engine`).

On a GPU the scatter is by atomic adds, so the order of a node's force sum, and with it the
last bits, can change from run to run. On a CPU with few threads the kernels run serially, in
the `mass_spring` engine's order, and agree with it to ~1e-17 m (the compiler fuses a few
multiply-adds differently; tests/test_mass_spring.py); there the per-pair engine is faster.
"""
from __future__ import annotations

import math

import numpy as np
import taichi as ti

from .. import ENGINES
from ..base import (OK, BatchInput, Engine, RawResult, flag_nonfinite, nan_after_failure,
                    sample_times)
from .engine import MassSpringEngine
from .lattice_step import LatticeAD

CHUNK = 1024     # steps per drive table


@ENGINES.register("mass_spring_nodes")
class MassSpringNodeEngine(Engine):
    """B lattices in (pair, node) parallel kernels; fields allocated once per batch shape."""

    name = "mass_spring_nodes"

    def __init__(self, preset, batch_size: int, canvas, body_diagonals: bool = False):
        super().__init__(preset, batch_size, canvas)
        self.eng = MassSpringEngine(preset, batch_size, tuple(canvas), body_diagonals)
        self.ad = LatticeAD(self.eng, slots=2, tab=CHUNK)
        self._trace = None

    def time_step(self, batch: BatchInput) -> float:
        return self.eng.time_step(batch)

    def _trace_field(self, n_samples: int):
        if self._trace is None or self._trace.shape[1] != n_samples:
            self._trace = ti.field(float, shape=(self.batch_size, max(n_samples, 1), 3))
        return self._trace

    def run(self, batch: BatchInput) -> RawResult:
        e, ad, p = self.eng, self.ad, self.preset
        dt = e.time_step(batch)
        steps, samples = sample_times(dt, p.total_time, p.sample_interval, start=p.settle_time)
        e.dt = dt
        lats = e._pack(batch)                       # the engine's lattices, at rest
        ad.load(lats, p)
        ad.status.fill(OK)
        ad.fail_step.fill(-1)
        tr = self._trace_field(len(samples))
        tr.fill(0.0)
        args = (dt, p.gravity, (p.runaway_limit * p.voxel_size) ** 2, p.floor_height)
        omega = 2 * math.pi / p.actuation_period
        n_run = samples[-1]                  # the steps after the last sample change nothing
        sample_at = {n: k for k, n in enumerate(samples)}
        ad.start()
        cfg = ti.lang.impl.current_cfg()
        scalarize = cfg.force_scalarize_matrix
        try:
            # compiled as the forward-mode runner compiles them (matrices scalarised in the
            # frontend): in a process where the gradient's runners had run first (the test
            # suite), Taichi 1.7.4 otherwise failed an assertion (UnaryOpStmt on AllocaStmt)
            cfg.force_scalarize_matrix = True
            ad.clear_force(0)
            ad.clear_force(1)
            for n0 in range(0, n_run, CHUNK):
                m = min(CHUNK, n_run - n0)
                ad.drive_table(n0, m, dt, p.settle_time, omega)
                for j in range(m):
                    n = n0 + j
                    c = ad.step(n, j, args, clear=True)   # f of step n is step n + 2's
                    if n + 1 in sample_at:
                        ad.trace(c, tr, sample_at[n + 1])
        finally:
            cfg.force_scalarize_matrix = scalarize
        trace = np.empty((self.batch_size, len(samples), 4))
        trace[:, :, 0] = np.array(samples) * dt
        trace[:, :, 1:] = tr.to_numpy()[:, :len(samples)]
        status = ad.status.to_numpy().astype(np.int64)
        fstep = ad.fail_step.to_numpy()
        # the node update flags runaways; a non-finite state stays so and shows in the trace
        # or in the last state
        flag_nonfinite(trace, ad.x.to_numpy()[n_run % 2], samples, status, fstep, n_run)
        nan_after_failure(trace, samples, status, fstep)
        fail_time = np.where(status != OK, fstep * dt, np.nan)
        return RawResult(trace=trace, status=status, fail_time=fail_time, dt=dt, steps=steps)
