"""Reverse-mode gradient of a voxel_body run with segment checkpointing.

The engine's own kernels (VoxelBodyEngine._bonds, _contacts, _integrate) run on time-indexed
state fields with K + 1 slots: step j of a segment reads slot j and writes slot j + 1, so no
element read is ever overwritten and Taichi's kernel.grad gives the exact adjoint of each
step. The state at the start of every segment is checkpointed (C segments); in the backward
pass each segment is recomputed from its checkpoint and back-propagated step by step. Memory:
(K + 1) slots (with adjoints) + C checkpoints, K ~ sqrt(steps), so O(sqrt(steps)).

Piecewise parts are held fixed: the small/large-angle bond switch decisions (an integer field
recomputed identically from each checkpoint) and the contact candidate lists (snapshotted at
every rebuild of the forward pass and restored in the backward pass) are constants of the
gradient; contact forces with `over > 0` are differentiated where they act.
"""

import math

import numpy as np
import taichi as ti

from .engines.base import OK, BatchInput, sample_times
from .engines.voxel_body import COLLISION_MODES, REBUILD_MOVE, VoxelBodyEngine

STATE = ("pos", "mom", "ang", "q", "s", "vel", "small", "last")   # carried between steps
REAL_STATE = ("pos", "mom", "ang", "q", "s", "vel", "last")
MAX_ONE_SEGMENT = 400      # runs up to this many steps keep every step (no recomputation)


def segment_length(steps: int, segment: int | None = None) -> int:
    """K: the whole run when short, else ~sqrt(steps) (memory ~ (K + steps / K) states)."""
    if segment:
        return max(1, min(int(segment), steps))
    if steps <= MAX_ONE_SEGMENT:
        return steps
    return int(math.ceil(math.sqrt(steps)))


@ti.data_oriented
class Checkpoints:
    """C saved states (the carried state fields of an engine, [C, B, ...])."""

    def __init__(self, eng: VoxelBodyEngine, count: int):
        B, NV, NB = eng.batch_size, eng.NV, eng.NB
        real = eng.real
        vec3, vec4 = ti.types.vector(3, real), ti.types.vector(4, real)
        C = self.count = max(int(count), 1)
        self.pos = ti.field(vec3, shape=(C, B, NV))
        self.mom = ti.field(vec3, shape=(C, B, NV))
        self.ang = ti.field(vec3, shape=(C, B, NV))
        self.q = ti.field(vec4, shape=(C, B, NV))
        self.s = ti.field(real, shape=(C, B, NV))
        self.vel = ti.field(vec3, shape=(C, B, NV))
        self.small = ti.field(ti.i32, shape=(C, B, NB))
        self.last = ti.Vector.field(9, real, shape=(C, B, NB))


@ti.kernel
def _copy_state(src: ti.template(), a: ti.i32, dst: ti.template(), c: ti.i32):
    """dst[slot c] = src[slot a] for every carried state field."""
    for b, v in ti.ndrange(src.pos.shape[1], src.pos.shape[2]):
        dst.pos[c, b, v] = src.pos[a, b, v]
        dst.mom[c, b, v] = src.mom[a, b, v]
        dst.ang[c, b, v] = src.ang[a, b, v]
        dst.q[c, b, v] = src.q[a, b, v]
        dst.s[c, b, v] = src.s[a, b, v]
        dst.vel[c, b, v] = src.vel[a, b, v]
    for b, k in ti.ndrange(src.last.shape[1], src.last.shape[2]):
        dst.small[c, b, k] = src.small[a, b, k]
        dst.last[c, b, k] = src.last[a, b, k]


@ti.kernel
def _carry_grad(e: ti.template(), a: ti.i32, c: ti.i32):
    """Adjoint of slot a -> slot c (a != c), then _zero_grad_except(c)."""
    for b, v in ti.ndrange(e.pos.shape[1], e.pos.shape[2]):
        e.pos.grad[c, b, v] = e.pos.grad[a, b, v]
        e.mom.grad[c, b, v] = e.mom.grad[a, b, v]
        e.ang.grad[c, b, v] = e.ang.grad[a, b, v]
        e.q.grad[c, b, v] = e.q.grad[a, b, v]
        e.s.grad[c, b, v] = e.s.grad[a, b, v]
        e.vel.grad[c, b, v] = e.vel.grad[a, b, v]
    for b, k in ti.ndrange(e.last.shape[1], e.last.shape[2]):
        e.last.grad[c, b, k] = e.last.grad[a, b, k]


@ti.kernel
def _zero_grad_except(e: ti.template(), c: ti.i32):
    """Zero the state adjoints of every slot but c, and all step-local force adjoints."""
    z3 = ti.Vector.zero(e.real, 3)
    for t, b, v in e.pos:
        if t != c:
            e.pos.grad[t, b, v] = z3
            e.mom.grad[t, b, v] = z3
            e.ang.grad[t, b, v] = z3
            e.q.grad[t, b, v] = ti.Vector.zero(e.real, 4)
            e.s.grad[t, b, v] = 0.0
            e.vel.grad[t, b, v] = z3
        e.fcol.grad[t, b, v] = z3
    for t, b, k in e.last:
        if t != c:
            e.last.grad[t, b, k] = ti.Vector.zero(e.real, 9)
        e.fout.grad[t, b, k] = ti.Vector.zero(e.real, 12)


@ti.kernel
def _inject(e: ti.template(), t: ti.i32, g: ti.types.ndarray()):
    """Adjoint of a trace sample (the weighted mean voxel centre): g[b, :] is
    d loss / d sample divided by the pair's weight sum."""
    for b, v in e.few:
        w = e.few[b, v]
        if v < e.nv[b] and w != 0:
            e.pos.grad[t, b, v] += w * ti.Vector([g[b, 0], g[b, 1], g[b, 2]])


class VoxelBodyGradient:
    """Fitness and d fitness / d phase of B pairs of one canvas under one voxel_body preset."""

    def __init__(self, preset, batch_size: int, canvas, steps: int, segment: int | None = None):
        self.preset = preset
        self.steps = steps
        self.K = segment_length(steps, segment)
        self.n_seg = -(-steps // self.K)
        self.eng = VoxelBodyEngine(preset, batch_size, tuple(canvas), slots=self.K + 1,
                                   needs_grad=True)
        self.ckpt = Checkpoints(self.eng, self.n_seg) if self.n_seg > 1 else None

    def field_bytes(self) -> int:
        """Bytes held in Taichi fields for this gradient (state slots, adjoints, checkpoints)."""
        e = self.eng
        per_voxel = (3 + 3 + 3 + 4 + 1 + 3 + 3) * 2 + 2 + 2 * 6    # time state with adjoints
        per_bond = (9 + 12) * 2 + 1
        item = 8 if e.real == ti.f64 else 4
        n = (self.K + 1) * e.batch_size * (e.NV * per_voxel + e.NB * per_bond) * item
        if self.ckpt is not None:
            n += self.n_seg * e.batch_size * (e.NV * 17 + e.NB * 10) * item
        return int(n)

    # ---- forward ---------------------------------------------------------------------------
    def _rebuild_due(self, acc, n, j, dt, setups, mode, snaps):
        e = self.eng
        if n > 1:
            acc += np.abs(e.maxvel.to_numpy() * dt / self.preset.voxel_size)
        due = acc > REBUILD_MOVE
        if n > 1:
            due &= e.status.to_numpy() == OK
        if due.any():
            e._rebuild(setups, np.flatnonzero(due), mode, first=(n == 1), slot=j)
            acc[due] = 0.0
            snaps.append((n, e.cstart.to_numpy(), e.cidx.to_numpy()))

    def _restore_list(self, snaps, n):
        """Put back the contact lists that were in force at step n."""
        e = self.eng
        cur = None
        for sn in snaps:
            if sn[0] <= n:
                cur = sn
        if cur is None or getattr(self, "_list_at", None) is cur:
            return
        cs, ci = cur[1], cur[2]
        if ci.shape[1] != e.cap:
            pad = np.zeros((e.batch_size, e.cap), dtype=np.int32)
            pad[:, :ci.shape[1]] = ci
            ci = pad
        e.cstart.from_numpy(cs)
        e.cidx.from_numpy(ci)
        self._list_at = cur

    def value_and_grad(self, batch: BatchInput, trace_grad):
        """Run the batch, call trace_grad(trace [B, S, 4], ok [B]) -> (fitness [B],
        d fitness / d trace [B, S, 4]) and return (fitness, d fitness / d phase [B, nx, ny, nz]
        in m per cycle, trace, status)."""
        e, p = self.eng, self.preset
        B = batch.batch_size
        dt = e.time_step(batch)
        steps, sample_steps = sample_times(dt, p.total_time, p.sample_interval,
                                           start=p.settle_time)
        assert steps == self.steps, (steps, self.steps)
        sample_of = {n: i for i, n in enumerate(sample_steps)}
        setups = e._load(batch)
        mode = COLLISION_MODES[p.self_collision]
        nvmax = max(s.nv for s in setups)
        nbmax = max(max(s.nb for s in setups), 1)
        e._reset(len(sample_steps))
        t_prev, t_after = np.zeros(steps + 1), np.zeros(steps + 1)
        t = 0.0
        for n in range(1, steps + 1):       # the engine's clock, summed the same way
            t_prev[n] = t
            t = t + dt
            t_after[n] = t
        K = self.K
        snaps: list = []
        self._list_at = None
        acc = np.full(B, np.inf)
        for n in range(1, steps + 1):
            j = (n - 1) % K
            if j == 0 and n > 1:
                _copy_state(e, K, e, 0)
            if j == 0 and self.ckpt is not None:
                _copy_state(e, 0, self.ckpt, (n - 1) // K)
            if mode:
                self._rebuild_due(acc, n, j, dt, setups, mode, snaps)
            e._step(j, j + 1, nbmax, nvmax, dt, t_prev[n], n, mode, 1)
            e._pairs(e.trace, j + 1, nvmax, t_after[n], sample_of.get(n, -1))
        trace = e.trace.to_numpy()
        status = e.status.to_numpy().astype(np.int64)
        ok = status == OK
        fit, gtr = trace_grad(trace, ok)
        wsum = batch.free_end.reshape(B, -1).sum(axis=1)
        gtr = np.where(ok[:, None, None], gtr, 0.0) / wsum[:, None, None]

        # ---- backward, segment by segment ----------------------------------------------------
        e.phase.grad.fill(0.0)
        for name in REAL_STATE + ("fout", "fcol"):
            getattr(e, name).grad.fill(0.0)
        for seg in reversed(range(self.n_seg)):
            n0, n1 = seg * K + 1, min(steps, (seg + 1) * K)
            if seg != self.n_seg - 1:            # recompute this segment from its checkpoint
                _copy_state(self.ckpt, seg, e, 0)
                for n in range(n0, n1 + 1):
                    if mode:
                        self._restore_list(snaps, n)
                    e._step(n - n0, n - n0 + 1, nbmax, nvmax, dt, t_prev[n], n, mode, 0)
                _carry_grad(e, 0, n1 - n0 + 1)
                _zero_grad_except(e, n1 - n0 + 1)
            for n in range(n1, n0 - 1, -1):
                if n in sample_of:
                    g = np.ascontiguousarray(gtr[:, sample_of[n], 1:4])
                    _inject(e, n - n0 + 1, g)
                if mode:
                    self._restore_list(snaps, n)
                e._step_grad(n - n0, n - n0 + 1, nbmax, nvmax, dt, t_prev[n], n, mode)
        # slot 0 of the first segment is the initial state: d/d phase is complete
        gph = e.phase.grad.to_numpy()                       # [B, NV, 2]: d/d (cos, sin)
        ph = np.take_along_axis(batch.phases.reshape(B, -1), e._flat, axis=1)
        two_pi = 2.0 * np.pi
        dphi = two_pi * (-np.sin(two_pi * ph) * gph[..., 0] + np.cos(two_pi * ph) * gph[..., 1])
        valid = np.arange(e.NV)[None, :] < e._nv_np[:, None]
        out = np.zeros((B, int(np.prod(e.canvas))))
        for b in range(B):
            out[b, e._flat[b, valid[b]]] = dphi[b, valid[b]]
        out = out.reshape((B,) + tuple(e.canvas))
        out[~ok] = np.nan
        return fit, out, trace, status
