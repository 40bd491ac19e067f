"""The checkpointed reverse-mode adjoint shared by every engine with a phase gradient.

An engine's adjoint (a `SegmentedAdjoint` subclass, in the engine's package) keeps K + 1 time
slots of its state: step j of a segment reads slot j and writes slot j + 1, so no value read
in a step is overwritten and the adjoint of each step is exact. The driver (`value_and_grad`)
owns the rest, the same for every engine:

* segment length K (`segment_length`): the whole run when the engine says it fits, else
  ceil(sqrt(steps)), so memory ~ (K + steps / K) states;
* checkpoint storage (`Checkpoints`): the state at every segment start, [C, ...];
* the forward pass: segment by segment, checkpointing each start, taking the trace samples;
* the reverse sweep: latest segment first, each recomputed from its checkpoint, its end
  adjoint carried from the next segment, the trace adjoints injected at their samples, then
  back-propagated step by step.

Adjoints are registered by engine name in `ADJOINTS` (engines/__init__.py), beside the engine.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
import taichi as ti

from .base import OK, BatchInput


def segment_length(steps: int, segment: int | None = None, whole_run: bool = False) -> int:
    """K: the given segment length (at most the run), else the whole run when `whole_run`,
    else ceil(sqrt(steps))."""
    if segment:
        return max(1, min(int(segment), steps))
    if whole_run:
        return max(1, int(steps))
    return max(1, int(math.ceil(math.sqrt(steps))))


@ti.data_oriented
class Checkpoints:
    """`count` saved states: one field [count, *shape] per (name, dtype, shape) of the spec,
    as attributes and, in spec order, as the tuple `state` (for ti.static loops)."""

    def __init__(self, count: int, spec):
        self.count = max(int(count), 1)
        fields = []
        for name, dtype, shape in spec:
            f = ti.field(dtype, shape=(self.count,) + tuple(shape))
            setattr(self, name, f)
            fields.append(f)
        self.state = tuple(fields)


class SegmentedAdjoint(ABC):
    """The contract an engine's adjoint implements for the driver (steps are 0-based: step n
    takes the state after n steps to the state after n + 1; a segment's steps n0 .. n0 + m - 1
    use slots 0 .. m).

    Attributes set by `__init__`: preset, steps, K (segment length), n_seg (segments of the
    whole run), ckpt (Checkpoints, or None for one segment).
    """

    #: the trace adjoints of a segment are added before its reverse sweep (True) or as the
    #: sweep reaches each sample (False); both are exact, they differ in rounding only
    inject_before_sweep = False

    def __init__(self, preset, batch_size: int, canvas, steps: int, segment: int | None = None):
        self.preset = preset
        self.steps = int(steps)
        self.K = segment_length(self.steps, segment,
                                self.fits_whole_run(batch_size, tuple(canvas), self.steps))
        self.n_seg = -(-self.steps // self.K)
        self.build(batch_size, tuple(canvas))
        self.ckpt = (Checkpoints(self.n_seg, self.checkpoint_spec())
                     if self.n_seg > 1 else None)

    # ---- what the engine provides --------------------------------------------------------
    def fits_whole_run(self, batch_size: int, canvas, steps: int) -> bool:
        """Whether the run is short enough to keep every step (one segment)."""
        return False

    @abstractmethod
    def build(self, batch_size: int, canvas) -> None:
        """Allocate the engine and its K + 1 slots (self.K is set)."""

    @abstractmethod
    def checkpoint_spec(self) -> list:
        """[(name, dtype, shape without the checkpoint axis)] of the carried state."""

    @abstractmethod
    def begin(self, batch: BatchInput):
        """Load the batch at rest; returns (dt, sample steps (1-based), steps to run)."""

    @abstractmethod
    def save(self, c: int) -> None:
        """Checkpoint c = the current state."""

    @abstractmethod
    def load(self, c: int) -> None:
        """The current state (slot 0) = checkpoint c."""

    @abstractmethod
    def forward(self, n0: int, m: int, sample_at: dict, trace: np.ndarray) -> None:
        """Steps n0 .. n0 + m - 1 of the forward pass from the current state; trace[:, k, 1:]
        filled at every step n with sample_at[n] = k."""

    @abstractmethod
    def finish_forward(self, trace: np.ndarray, samples) -> tuple[np.ndarray, np.ndarray]:
        """(trace [B, S, 4], status [B]) of the forward pass (failed pairs NaN after failing)."""

    def forward_fills_slots(self) -> bool:
        """Whether the forward pass left the last segment's states in the slots."""
        return True

    def begin_reverse(self, ok: np.ndarray) -> None:
        """Zero the adjoints before the reverse sweep (ok: the pairs that did not fail)."""

    def begin_segment(self, n0: int, m: int) -> None:
        """Called before the reverse sweep of each segment (e.g. to set drive tables)."""

    @abstractmethod
    def replay(self, n0: int, m: int) -> None:
        """Recompute steps n0 .. n0 + m - 1 from slot 0 into slots 1 .. m (branches as taken
        in the forward pass)."""

    @abstractmethod
    def carry(self, m: int) -> None:
        """Slot m's adjoint = slot 0's (the next segment's start); every other slot's zeroed."""

    @abstractmethod
    def inject(self, j: int, g: np.ndarray) -> None:
        """Add the adjoint g [B, 3] of a trace sample taken at slot j."""

    @abstractmethod
    def step_grad(self, n: int, j: int) -> None:
        """Adjoint of step n, slot j -> j + 1."""

    def sweep(self, n0: int, m: int) -> None:
        """Adjoint of a segment's steps n0 + m - 1 .. n0 after its trace adjoints were injected
        (inject_before_sweep): step_grad step by step, unless the engine runs it in one go."""
        for j in range(m - 1, -1, -1):
            self.step_grad(n0 + j, j)

    @abstractmethod
    def phase_grad(self, batch: BatchInput) -> np.ndarray:
        """d loss / d phase [B, nx, ny, nz] (per cycle) after the sweep."""

    def sweep_steps(self) -> int:
        """Steps simulated per pair by one value_and_grad: the forward run, the recomputation
        of every segment but the last, the reverse sweep."""
        return 2 * self.steps + (self.n_seg - 1) * self.K

    def field_bytes(self) -> int:
        """Bytes of the Taichi fields this adjoint holds (0 if not reported)."""
        return 0

    # ---- the driver ----------------------------------------------------------------------
    def value_and_grad(self, batch: BatchInput, trace_grad):
        """Run the batch, call trace_grad(trace [B, S, 4], ok [B]) -> (fitness [B],
        d fitness / d trace [B, S, 4]) and return (fitness, d fitness / d phase
        [B, nx, ny, nz] in m per cycle, NaN for failed pairs; trace, status)."""
        return run(self, batch, trace_grad)


def run(adj: SegmentedAdjoint, batch: BatchInput, trace_grad):
    """The checkpointed forward pass and reverse sweep of `adj` (see the module docstring)."""
    dt, samples, n_run = adj.begin(batch)
    K = adj.K
    n_seg = -(-n_run // K)
    sample_at = {n: k for k, n in enumerate(samples)}
    trace = np.zeros((batch.batch_size, len(samples), 4))
    trace[:, :, 0] = np.asarray(samples) * dt
    for seg in range(n_seg):
        if adj.ckpt is not None:
            adj.save(seg)
        adj.forward(seg * K, min(K, n_run - seg * K), sample_at, trace)
    trace, status = adj.finish_forward(trace, samples)
    ok = status == OK
    fit, gtr = trace_grad(trace, ok)
    gtr = np.where(ok[:, None, None], gtr, 0.0)
    adj.begin_reverse(ok)
    filled = adj.forward_fills_slots()
    for seg in reversed(range(n_seg)):
        n0 = seg * K
        m = min(K, n_run - n0)
        last = seg == n_seg - 1
        adj.begin_segment(n0, m)
        if n_seg > 1 and not (last and filled):     # recompute from its checkpoint
            adj.load(seg)
            adj.replay(n0, m)
        if not last:
            adj.carry(m)
        if adj.inject_before_sweep:
            for n in range(n0 + 1, n0 + m + 1):
                if n in sample_at:
                    adj.inject(n - n0, np.ascontiguousarray(gtr[:, sample_at[n], 1:4]))
            adj.sweep(n0, m)
            continue
        for j in range(m - 1, -1, -1):
            if n0 + j + 1 in sample_at:
                adj.inject(j + 1, np.ascontiguousarray(gtr[:, sample_at[n0 + j + 1], 1:4]))
            adj.step_grad(n0 + j, j)
    g = adj.phase_grad(batch)
    g[~ok] = np.nan
    return fit, g, trace, status
