"""Gradients of fitness with respect to every voxel's phase offset (Taichi reverse-mode autodiff
through the engine's own kernels; see docs/gradients.md).

    fit, g = value_and_grad("paper", morphologies, phases)     # phases [B, nx, ny, nz], cycles
    # fit [B] in m, g [B, nx, ny, nz] in m per cycle (0 on passive and empty cells)

    f, d = jvp("physical", morphologies, phases, direction)      # forward mode, mass_spring
    # d [B]: d fitness along the phase direction [B, nx, ny, nz] (m per cycle)

Engines with a gradient: those with an adjoint registered in engines.ADJOINTS (beside the
engine, in its package; run by the shared checkpointed driver engines/adjoint.py); with a
forward-mode directional derivative: engines.JVPS. Metric adjoints: metrics.METRIC_ADJOINTS.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from . import backend
from .engines.base import sample_times
from .engines import ADJOINTS, JVPS
from .errors import SimulationError, SoftbotError
from .metrics import METRIC_ADJOINTS, METRICS
from .morphology import Morphology
from .preset import Preset, load_preset
from .simulator import Simulator


class GradientError(SoftbotError):
    """A gradient was asked for something the autodiff path does not cover."""


def metric_and_grad(metric: str, trace: np.ndarray, ok: np.ndarray):
    """Fitness [B] (NaN where a pair failed) and its adjoint with respect to the trace."""
    METRICS.get(metric)                            # one-line error for an unknown name
    if metric not in METRIC_ADJOINTS:
        raise GradientError(f"metric '{metric}' has no gradient; known: "
                            f"{', '.join(METRIC_ADJOINTS.names())}")
    tr = np.nan_to_num(np.asarray(trace, dtype=np.float64))
    fit, g = METRIC_ADJOINTS.get(metric)(tr)
    return np.where(ok, fit, np.nan), g


# ---- the API ---------------------------------------------------------------------------------
# adjoint runners kept per process (each holds its K + 1 state slots), of the current runtime
RUNNERS = backend.RuntimeCache(16)
_SIMS: dict = {}


def _simulator(preset: Preset, arch: str, threads: int | None = None) -> Simulator:
    """One Simulator per (preset, arch, threads): its engines give the step count and the
    forward runs."""
    key = (repr(preset), arch, threads)
    if key not in _SIMS:
        _SIMS[key] = Simulator(preset, arch=arch, threads=threads)
    return _SIMS[key]


def _runner_class(preset: Preset, engine: str, forward_mode: bool = False):
    """The adjoint (or forward-mode) class registered beside the engine."""
    reg, what = (JVPS, "forward-mode derivative") if forward_mode else (ADJOINTS, "gradient")
    if engine not in reg:
        raise GradientError(f"preset '{preset.name}': no {what} for the '{engine}' engine; "
                            f"engines with one: {', '.join(reg.names())}")
    return reg.get(engine)


def _runner(preset: Preset, sim: Simulator, batch, segment, forward_mode: bool = False):
    cls = _runner_class(preset, sim.engine_name, forward_mode)
    backend.init(sim.arch, preset.precision, sim.threads)
    eng_dt = sim.engine_for(batch.batch_size, batch.canvas).time_step(batch)
    steps, _ = sample_times(eng_dt, preset.total_time, preset.sample_interval,
                            start=preset.settle_time)
    key = (repr(preset), batch.batch_size, tuple(batch.canvas), steps, segment, cls)
    args = () if forward_mode else (segment,)
    return RUNNERS.get(key, lambda: cls(preset, batch.batch_size, batch.canvas, steps, *args))


def value_and_grad(preset: "str | Preset", morphologies: "Morphology | Sequence[Morphology]",
                   phases: np.ndarray, metric: str | None = None, arch: str = "cpu",
                   segment: int | None = None, return_runner: bool = False,
                   threads: int | None = None):
    """(fitness [B], d fitness / d phase [B, nx, ny, nz]) in m and m per cycle.

    Batched like Simulator.run (one morphology broadcast over the phase arrays, or one phase
    array over the morphologies). Failed pairs get NaN fitness and NaN gradient. segment: the
    checkpointed segment length K (default: the engine adjoint's rule, ~sqrt(steps) for long
    runs). threads: CPU threads of the Taichi runtime (default: Taichi's, or
    TAICHI_SOFTBOT_THREADS).
    """
    p = preset if isinstance(preset, Preset) else load_preset(preset)
    metric = metric or p.metric
    sim = _simulator(p, arch, threads)
    batch = sim.prepare(morphologies, phases)
    if segment is not None and int(segment) < 1:
        raise GradientError(f"segment must be a positive number of steps, got {segment}")
    runner = _runner(p, sim, batch, segment)
    fit, g, _, _ = runner.value_and_grad(batch, lambda tr, ok: metric_and_grad(metric, tr, ok))
    return (fit, g, runner) if return_runner else (fit, g)


def jvp(preset: "str | Preset", morphologies: "Morphology | Sequence[Morphology]",
        phases: np.ndarray, direction: np.ndarray, metric: str | None = None,
        arch: str = "cpu", threads: int | None = None):
    """(fitness [B], d fitness along direction [B]) by forward-mode autodiff: one pass, memory
    independent of the run's length. direction: phase tangent [B, nx, ny, nz] or [nx, ny, nz]
    (cycles; only active voxels count). Failed pairs get NaN."""
    p = preset if isinstance(preset, Preset) else load_preset(preset)
    metric = metric or p.metric
    sim = _simulator(p, arch, threads)
    batch = sim.prepare(morphologies, phases)
    d = np.asarray(direction, dtype=np.float64)
    if d.shape == tuple(batch.canvas):
        d = np.broadcast_to(d, batch.phases.shape)
    if d.shape != batch.phases.shape or not np.all(np.isfinite(d)):
        raise GradientError(f"direction must be finite, of shape {batch.phases.shape} or "
                            f"{tuple(batch.canvas)}; got {d.shape}")
    runner = _runner(p, sim, batch, None, forward_mode=True)
    fit, dd, _, _ = runner.jvp(batch, d, lambda tr, ok: metric_and_grad(metric, tr, ok))
    return fit, dd


def fitness(preset, morphologies, phases, metric: str | None = None, arch: str = "cpu",
            threads: int | None = None):
    """Plain forward fitness [B] through the Simulator (the reference for finite differences)."""
    p = preset if isinstance(preset, Preset) else load_preset(preset)
    return _simulator(p, arch, threads).run(morphologies, phases).fitness(metric or p.metric)


def mean_value_and_grad(preset, morphologies: Sequence[Morphology], phase: np.ndarray,
                        metric: str | None = None, arch: str = "cpu",
                        threads: int | None = None):
    """One phase array [nx, ny, nz] applied to every morphology: (mean fitness, its gradient
    [nx, ny, nz]), the objective of a controller shared by a morphology set."""
    morphs = list(morphologies)
    ph = np.repeat(np.asarray(phase, dtype=np.float64)[None], len(morphs), axis=0)
    fit, g = value_and_grad(preset, morphs, ph, metric=metric, arch=arch, threads=threads)
    return float(np.mean(fit)), g.mean(axis=0)


__all__ = ["value_and_grad", "mean_value_and_grad", "metric_and_grad", "fitness", "jvp",
           "GradientError", "SimulationError"]
