"""The simulator facade: morphologies and phase arrays in, per-pair traces and status out.

    sim = Simulator("paper")                      # CPU, float64
    res = sim.run([m1, m2], phases)               # phases: [B, nx, ny, nz] in cycles
    res.fitness("dz")                             # [B], NaN for failed pairs

One call simulates the whole batch in the same Taichi fields. Engines are shared by every
Simulator of the process, per (engine, preset, batch size, canvas): a kernel is instantiated
for one engine's fields, so a new engine costs a compile or a load from Taichi's offline
cache (seconds either way; docs/performance.md), and repeated calls with the same preset and
shape, from any Simulator, reuse the fields and the compiled kernels.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import backend
from .engines import ENGINES
from .capabilities import check_runnable
from .engines.base import (MAX_FRAMES, OK, REASONS, STATUS_NAMES, BatchInput, RawResult,
                           filled_voxels)
from .errors import SimulationError
from .materials import VoxelProperties
from .morphology import Morphology
from .preset import Preset, load_preset


@dataclass
class PairResult:
    trace: np.ndarray   # [S, 4]: t, x, y, z
    dt: float
    steps: int
    status: str         # "ok" or "failed"
    reason: str | None


@dataclass
class BatchResult:
    trace: np.ndarray        # [B, S, 4]
    status_code: np.ndarray  # [B]
    fail_time: np.ndarray    # [B]
    dt: float
    steps: int
    # run(..., record_frames=K): every filled voxel's centre (m) at F <= K times spread evenly
    # over the run, rest state and final state included: float32 [B, F, V, 3], pair b's
    # voxels in the order of frame_voxels[b] (int [B, V, 3] canvas indices, -1 past its
    # count; NaN positions there); frame_times [F] s. None unless asked for.
    frames: np.ndarray | None = None
    frame_times: np.ndarray | None = None
    frame_voxels: np.ndarray | None = None

    @property
    def ok(self) -> np.ndarray:
        return self.status_code == OK

    @property
    def status(self) -> list[str]:
        return [STATUS_NAMES[int(c)] for c in self.status_code]

    @property
    def reasons(self) -> list[str | None]:
        return [None if c == OK else f"{REASONS[int(c)]} at t={t:.4g} s"
                for c, t in zip(self.status_code, self.fail_time)]

    def __len__(self) -> int:
        return len(self.status_code)

    def __getitem__(self, i: int) -> PairResult:
        return PairResult(self.trace[i], self.dt, self.steps, self.status[i], self.reasons[i])

    def fitness(self, metric: str = "dz") -> np.ndarray:
        from .metrics import evaluate_metric
        return evaluate_metric(metric, self)


def free_end_weights(m: Morphology, spec, preset: "Preset | None" = None) -> np.ndarray:
    """Weights over voxels whose weighted mean centre is the traced point: a free end of a
    clamped body, or "com", the centre of mass of all filled voxels (voxel masses from their
    materials' densities, the preset's where a material has none; default preset: paper)."""
    w = np.zeros(m.shape)
    nx, ny, nz = m.shape
    if isinstance(spec, str) and spec == "com":
        rho = m.properties(preset if preset is not None else load_preset()).density
        w = np.where(m.filled, rho, 0.0)
        w /= w.sum()
    elif isinstance(spec, str) and spec == "corner":
        # the authors' "voxel with the highest index" (x + nx*y + nx*ny*z), filled voxels only
        flat = m.filled.transpose(2, 1, 0).reshape(-1)
        k = int(np.flatnonzero(flat)[-1])
        z, rem = divmod(k, nx * ny)
        y, x = divmod(rem, nx)
        w[x, y, z] = 1.0
    elif isinstance(spec, str) and spec == "x_face":
        face = m.filled[nx - 1]
        if not face.any():
            raise SimulationError(f"{m.name}: free_end 'x_face' but the x={nx - 1} face is empty")
        w[nx - 1][face] = 1.0 / face.sum()
    else:
        x, y, z = (int(v) for v in spec)
        if not (0 <= x < nx and 0 <= y < ny and 0 <= z < nz) or not m.filled[x, y, z]:
            raise SimulationError(f"{m.name}: free_end voxel {spec} is outside or empty")
        w[x, y, z] = 1.0
    return w


# engines shared by the Simulators of this process, per (engine class, preset, batch size,
# canvas); those of an earlier Taichi runtime are dropped (their fields were freed)
SHARED_ENGINES = backend.RuntimeCache(24)


def shared_engine(cls, preset: Preset, batch_size: int, canvas: tuple):
    """The process's engine of class `cls` for this preset and batch shape, built on first use
    in the current Taichi runtime."""
    return SHARED_ENGINES.get((cls, repr(preset), int(batch_size), tuple(canvas)),
                              lambda: cls(preset, int(batch_size), tuple(canvas)))


class Simulator:
    """Runs batches of (morphology, phases) pairs under one preset on one Taichi backend."""

    def __init__(self, preset: "str | Preset" = "paper", arch: str = "cpu",
                 engine: str | None = None, threads: int | None = None):
        self.preset = preset if isinstance(preset, Preset) else load_preset(preset)
        self.engine_name = engine or self.preset.engine
        self.engine_cls = ENGINES.get(self.engine_name)
        self.arch = arch
        self.threads = threads
        self._engines: dict = {}
        self._generation = None

    def engine_for(self, batch_size: int, canvas):
        """The engine for batches of this size and canvas: the process's shared one for this
        preset (`shared_engine`); all are dropped when the Taichi runtime restarts."""
        gen = backend.init(self.arch, self.preset.precision, self.threads)
        if gen != self._generation:
            self._engines.clear()
            self._generation = gen
        key = (batch_size, tuple(canvas))
        if key not in self._engines:
            cls = self.engine_cls
            # an engine whose layout suits only CPUs names its GPU layout (same physics)
            if self.arch != "cpu" and getattr(cls, "gpu_engine", None):
                cls = ENGINES.get(cls.gpu_engine)
            self._engines[key] = shared_engine(cls, self.preset, batch_size, canvas)
        return self._engines[key]

    _engine = engine_for      # the former name, kept for callers outside the package

    def prepare(self, morphologies: "Morphology | Sequence[Morphology]",
                phases: np.ndarray) -> BatchInput:
        """Stack and check a batch. One morphology is broadcast over all phase arrays; a
        single [nx, ny, nz] phase array over all morphologies."""
        morphs = [morphologies] if isinstance(morphologies, Morphology) else list(morphologies)
        if not morphs:
            raise SimulationError("empty batch: no morphology given")
        phases = np.asarray(phases, dtype=np.float64)
        canvas = morphs[0].shape
        if any(m.shape != canvas for m in morphs):
            raise SimulationError("all morphologies of a batch must share one canvas shape; got "
                                  + ", ".join(sorted({str(m.shape) for m in morphs})))
        if phases.ndim == 3:
            phases = phases[None]
        if phases.ndim != 4 or phases.shape[1:] != canvas:
            raise SimulationError(f"phases must have shape [B, {canvas[0]}, {canvas[1]}, "
                                  f"{canvas[2]}] (indexed [b, x, y, z]); got {phases.shape}")
        if len(morphs) == 1 and phases.shape[0] > 1:
            morphs = morphs * phases.shape[0]
        if phases.shape[0] == 1 and len(morphs) > 1:
            phases = np.repeat(phases, len(morphs), axis=0)
        if phases.shape[0] != len(morphs):
            raise SimulationError(f"{len(morphs)} morphologies but {phases.shape[0]} phase arrays")
        if not np.all(np.isfinite(phases)):
            raise SimulationError("phases contain NaN or inf")
        # a population repeats the same few morphology objects: check and derive each once
        unique = {id(m): m for m in morphs}
        per = {k: (check_runnable(m, self.preset, self.engine_name).materials, m.fixed,
                   free_end_weights(m, self.preset.free_end, self.preset),
                   m.properties(self.preset))
               for k, m in unique.items()}
        rows = [per[id(m)] for m in morphs]
        return BatchInput(
            materials=np.stack([r[0] for r in rows]),
            fixed=np.stack([r[1] for r in rows]),
            phases=np.ascontiguousarray(phases),
            free_end=np.stack([r[2] for r in rows]),
            properties=VoxelProperties.stack(r[3] for r in rows),
        )

    def run(self, morphologies, phases, record_frames: int | None = None) -> BatchResult:
        """Simulate the batch; record_frames = K (1 .. MAX_FRAMES) also records every filled
        voxel's centre at K times spread evenly over the run (memory O(K V) per pair,
        whatever the step count; engines that provide it: mass_spring)."""
        if record_frames is not None and not (
                isinstance(record_frames, (int, np.integer)) and not isinstance(record_frames, bool)
                and 1 <= record_frames <= MAX_FRAMES):
            raise SimulationError(f"record_frames must be an integer 1..{MAX_FRAMES}, got "
                                  f"{record_frames!r}")
        batch = self.prepare(morphologies, phases)
        engine = self.engine_for(batch.batch_size, batch.canvas)
        if record_frames is None:
            raw: RawResult = engine.run(batch)
        else:
            if not engine.records_frames:
                raise SimulationError(f"engine '{self.engine_name}' cannot record per-voxel "
                                      f"frames (record_frames); mass_spring and voxel_body can")
            raw = engine.run(batch, record_frames=int(record_frames))
        out = BatchResult(raw.trace, raw.status, raw.fail_time, raw.dt, raw.steps)
        if raw.frames is not None:
            vox, V = filled_voxels(batch.materials)
            fv = -np.ones((batch.batch_size, V, 3), dtype=np.int64)
            for b, v in enumerate(vox):
                fv[b, :len(v)] = v
            out.frames, out.frame_times, out.frame_voxels = raw.frames, raw.frame_times, fv
        return out

    def time_step(self, morphologies, phases=None) -> float:
        morphs = [morphologies] if isinstance(morphologies, Morphology) else list(morphologies)
        if phases is None:
            phases = np.zeros((len(morphs),) + morphs[0].shape)
        batch = self.prepare(morphs, phases)
        return self.engine_for(batch.batch_size, batch.canvas).time_step(batch)
