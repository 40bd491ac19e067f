"""Reverse-mode gradient of an `mpm` run with segment checkpointing (runner of grad.py).

The engine's own step kernels (MPMEngine.step_frames, built with tape_steps = K so that particle
state has K + 1 frames) run with step j of a segment reading frame j and writing frame j + 1:
nothing read is overwritten and kernel.grad gives each step's exact adjoint. The grid is not
stored per step: the adjoint of a step (MPMEngine.step_frames_grad) clears the grid, recomputes
P2G and the grid update from frame j, then runs the kernels' .grad in reverse (DiffTaichi's).
Particle state at every segment start is checkpointed; in the backward pass each segment is
recomputed from its checkpoint. Memory ~ (K + 1) frames with adjoints + C checkpoints; a frame
is 24 floats per particle (3.9 MB with adjoints for a 20x8x8 body in f64), so K ~ sqrt(steps)
for every run length (not the whole run up to 400 steps, as for voxel_body).

Branches are held as taken (the floor's stick/slip choice, the clamp): the gradient is that of
the piecewise-smooth path the forward run followed.
"""

import math

import numpy as np
import taichi as ti

from .engines.base import OK, BatchInput, sample_times
from .engines.mpm import MPMEngine


def segment_length(steps: int, segment: int | None = None) -> int:
    """K: the given segment length (at most the run), else ceil(sqrt(steps)): memory
    ~ (K + steps / K) particle states, least at K ~ sqrt(steps)."""
    if segment:
        return max(1, min(int(segment), steps))
    return max(1, math.ceil(math.sqrt(steps)))


@ti.data_oriented
class Checkpoints:
    """C saved particle states (x, v, C, F), [C, B, P]."""

    def __init__(self, eng: MPMEngine, count: int):
        n, B, P = max(int(count), 1), eng.batch_size, eng.P
        self.count = n
        self.x = ti.Vector.field(3, float, shape=(n, B, P))
        self.v = ti.Vector.field(3, float, shape=(n, B, P))
        self.C = ti.Matrix.field(3, 3, float, shape=(n, B, P))
        self.F = ti.Matrix.field(3, 3, float, shape=(n, B, P))
        self.state = (self.x, self.v, self.C, self.F)   # as MPMEngine.state


@ti.kernel
def _save(e: ti.template(), a: ti.i32, ck: ti.template(), c: ti.i32):
    """ck[c] = frame a of the engine."""
    for b, p in e.x0:
        for k in ti.static(range(4)):
            ck.state[k][c, b, p] = e.state[k][b, a, p]


@ti.kernel
def _load(ck: ti.template(), c: ti.i32, e: ti.template(), a: ti.i32):
    """Frame a of the engine = ck[c]."""
    for b, p in e.x0:
        for k in ti.static(range(4)):
            e.state[k][b, a, p] = ck.state[k][c, b, p]


@ti.kernel
def _copy_frame(e: ti.template(), a: ti.i32, c: ti.i32):
    """Frame c = frame a (the last frame of a segment becomes the next one's first)."""
    for b, p in e.x0:
        for k in ti.static(range(4)):
            e.state[k][b, c, p] = e.state[k][b, a, p]


@ti.kernel
def _move_grad(e: ti.template(), a: ti.i32, c: ti.i32):
    """Adjoint of frame a moved to frame c; every other frame's adjoint zeroed."""
    for b, p in e.x0:
        for k in ti.static(range(4)):
            e.state[k].grad[b, c, p] = e.state[k].grad[b, a, p]
    for b, f, p in e.x:
        if f != c:
            e.x.grad[b, f, p] = ti.Vector.zero(float, 3)
            e.v.grad[b, f, p] = ti.Vector.zero(float, 3)
            e.C.grad[b, f, p] = ti.Matrix.zero(float, 3, 3)
            e.F.grad[b, f, p] = ti.Matrix.zero(float, 3, 3)


@ti.kernel
def _inject(e: ti.template(), f: ti.i32, g: ti.types.ndarray()):
    """Adjoint of a trace sample sum_p w_p x_p in frame f: g[b, :] = d loss / d sample."""
    for b, p in e.x0:
        w = e.pw[b, p]
        if p < e.n_p[b] and w != 0:
            e.x.grad[b, f, p] += w * ti.Vector([g[b, 0], g[b, 1], g[b, 2]])


class MPMGradient:
    """Fitness and d fitness / d phase of B pairs of one canvas under an `mpm` preset."""

    def __init__(self, preset, batch_size: int, canvas, steps: int, segment: int | None = None):
        self.preset = preset
        self.steps = int(steps)
        self.K = segment_length(self.steps, segment)
        self.n_seg = -(-self.steps // self.K)
        self.eng = MPMEngine(preset, batch_size, tuple(canvas), tape_steps=self.K)
        self.ckpt = Checkpoints(self.eng, self.n_seg) if self.n_seg > 1 else None

    def field_bytes(self) -> int:
        """Bytes held in Taichi fields: frames with adjoints, grid with adjoints, checkpoints."""
        e = self.eng
        item = 4 if e.preset.precision == "f32" else 8
        B, P, NF = e.batch_size, e.P, e.NF
        nodes = B * int(np.prod(e.G))
        n = NF * B * P * 24 * 2 + B * P * (3 + 1 + 1 + 4 + 2 * 2 + 1) + nodes * (1 + 3 + 1 + 3) * 2
        if self.ckpt is not None:
            n += self.n_seg * B * P * 24
        return int(n * item + nodes)

    def value_and_grad(self, batch: BatchInput, trace_grad):
        """Run the batch, call trace_grad(trace [B, S, 4], ok [B]) -> (fitness [B],
        d fitness / d trace [B, S, 4]) and return (fitness, d fitness / d phase [B, nx, ny, nz]
        in m per cycle, trace, status)."""
        e, p = self.eng, self.preset
        B = batch.batch_size
        dt = e.reset(batch)
        steps, sample_steps = sample_times(dt, p.total_time, p.sample_interval,
                                           start=p.settle_time)
        assert steps == self.steps, (steps, self.steps)
        sample_of = {n: i for i, n in enumerate(sample_steps)}
        last = sample_steps[-1]            # steps after the last sample change nothing
        K = self.K
        trace = np.zeros((B, len(sample_steps), 4))
        for n in range(last):              # step n: state after n steps -> after n + 1
            j = n % K
            if j == 0 and n > 0:
                _copy_frame(e, K, 0)
            if j == 0 and self.ckpt is not None:
                _save(e, 0, self.ckpt, n // K)
            e.step_frames(n, j, j + 1)
            if n + 1 in sample_of:
                e._trace_kernel(j + 1)
                trace[:, sample_of[n + 1], 0] = (n + 1) * dt
                trace[:, sample_of[n + 1], 1:] = e.trace_now.to_numpy()
        status = e.status.to_numpy().astype(np.int64)
        ok = status == OK
        trace[~ok, :, 1:] = np.nan
        fit, gtr = trace_grad(trace, ok)
        gtr = np.where(ok[:, None, None], gtr, 0.0)

        # ---- backward, segment by segment --------------------------------------------------
        for f in (e.x, e.v, e.C, e.F, e.pact):
            f.grad.fill(0.0)
        n_seg = -(-last // K)
        for seg in reversed(range(n_seg)):
            n0, n1 = seg * K, min(last, (seg + 1) * K)      # steps n0 .. n1 - 1
            if seg != n_seg - 1:             # recompute this segment from its checkpoint
                _load(self.ckpt, seg, e, 0)
                for n in range(n0, n1):
                    e.step_frames(n, n - n0, n - n0 + 1)
                _move_grad(e, 0, K)
            for n in range(n1 - 1, n0 - 1, -1):
                if n + 1 in sample_of:
                    g = np.ascontiguousarray(gtr[:, sample_of[n + 1], 1:4])
                    _inject(e, n + 1 - n0, g)
                e.step_frames_grad(n, n - n0, n - n0 + 1)
        # d/d (a cos 2 pi phi, a sin 2 pi phi) per particle -> d/d phi per voxel
        gp = e.pact.grad.to_numpy()                          # [B, P, 2]
        act = e.pact.to_numpy()
        dphi_p = 2 * np.pi * (-act[..., 1] * gp[..., 0] + act[..., 0] * gp[..., 1])
        out = np.zeros((B,) + tuple(e.canvas))
        for b in range(B):
            filled = batch.materials[b] != 0
            nv = int(filled.sum())
            out[b][filled] = dphi_p[b, :nv * e.ppv].reshape(nv, e.ppv).sum(axis=1)
        out[~ok] = np.nan
        return fit, out, trace, status
