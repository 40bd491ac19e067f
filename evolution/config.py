"""The configuration of an evolution run: plain dataclasses read from YAML, checked up front.

    run:            # RunSection: what to evolve, on what, for how long
      task: catheter-bend  # taichi_softbot.tasks: constraints, environment, metric
      algo: neat
      dict: fd
      generations: 200
      budget_steps: null   # or stop once this many pair-steps are simulated (docs/analysis.md)
    algorithm:      # the optimiser's own dataclass (OPTIMIZERS.get(algo).config_class)
      pop_size: 50
    decoder:        # genome -> phases (DECODERS); name null = the optimiser's default
      name: cppn
      options: {inputs: raw}
    preset_overrides:   # changes to the named preset's physics, e.g. {gravity: 9.81}
      {}

The task (taichi_softbot.tasks) gives the preset and morphology set of a run that names none,
sets its environment over the preset, picks the metric the run does not name and checks the
morphologies against its canvas and boundary conditions.

`resolve_config` turns such a mapping into live objects (optimiser class, decoder, preset,
morphologies) or raises a one-line ConfigError/RegistryError/... naming the bad key and the
allowed values, before any simulation starts.
"""
from __future__ import annotations

import builtins
import dataclasses
import inspect
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Literal

from taichi_softbot.dataconf import apply_overrides, from_dict, load_yaml, set_path, to_dict
from taichi_softbot.errors import ConfigError

SECTIONS = ("run", "algorithm", "decoder", "preset_overrides")


@dataclass
class RunSection:
    task: str = "catheter-bend"     # taichi_softbot.tasks name
    algo: str = "neat"              # OPTIMIZERS name
    dict: str | None = None         # activation dictionary of CPPN optimisers; null: fd
    generations: int = 200
    budget_steps: int | None = None  # stop once the run has simulated this many pair-steps
    seed: int = 0
    sams: str | None = None         # morphology set name or folder, or one morphology
    #                                 (load_group); null: the task's (authors)
    preset: str | None = None       # physics preset name or YAML path; null: the task's (paper)
    metric: str | None = None       # fitness metric (taichi_softbot.metrics); null: the
    #                                 task's, else the preset's
    aggregate: Literal["mean", "min", "median"] = "mean"   # over the morphologies (paper: mean)
    executor: str = "local"         # EXECUTORS name
    executor_options: Dict[str, Any] = field(default_factory=builtins.dict)
    arch: Literal["cpu", "cuda", "vulkan", "metal", "gpu"] = "cpu"
    threads: int | None = None      # CPU threads of the Taichi runtime; null: Taichi's default
    out: str | None = None          # run folder; null: runs/<algo>-<dict>-<sams>-s<seed>-<time>

    def check(self) -> None:
        if self.generations < 1:
            raise ConfigError(f"run.generations must be >= 1, got {self.generations}")
        if self.budget_steps is not None and self.budget_steps < 1:
            raise ConfigError(f"run.budget_steps must be >= 1 or null, got {self.budget_steps}")
        if self.seed < 0:
            raise ConfigError(f"run.seed must be >= 0, got {self.seed}")
        if self.threads is not None and not 1 <= self.threads <= MAX_THREADS:
            raise ConfigError(f"run.threads must be between 1 and {MAX_THREADS} or null, got "
                              f"{self.threads}")
        for k in ("task", "algo", "executor"):
            if not getattr(self, k):
                raise ConfigError(f"run.{k} must not be empty")
        for k in ("sams", "preset"):
            if getattr(self, k) is not None and not getattr(self, k):
                raise ConfigError(f"run.{k} must not be empty (null: the task's)")


@dataclass
class DecoderSection:
    name: str | None = None         # DECODERS name; null: the optimiser's `decoder`
    options: Dict[str, Any] = field(default_factory=dict)


# sizes beyond these would only exhaust memory when the optimiser builds its population
MAX_POP_SIZE = 1_000_000
MAX_HIDDEN = 10_000
MAX_THREADS = 1024         # CPU threads of a Taichi runtime (each has its own stack)

def _fields(cls) -> str:
    return ", ".join(f.name for f in dataclasses.fields(cls))


def _accepts(fn, name: str, explicit: bool = False) -> bool:
    """Whether callable `fn` takes keyword `name` (by name, or through **kwargs unless
    `explicit`)."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    if name in sig.parameters:
        return True
    return not explicit and any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())


@dataclass
class ResolvedRun:
    """A checked run configuration with its live pieces."""
    run: RunSection
    algorithm: Any                  # instance of the optimiser's config_class (or None)
    optimizer_class: type
    decoder_name: str
    decoder: Any                    # evolution.decoders.Decoder
    preset: Any                     # taichi_softbot.Preset (overrides applied)
    preset_overrides: dict
    morphologies: list
    metric: str
    dictionary: Any = None          # DICTIONARIES entry passed as activation_options
    task: Any = None                # taichi_softbot.tasks.Task

    def to_dict(self) -> dict:
        """The resolved configuration, as written to the run's config.yaml."""
        return {
            "run": to_dict(self.run),
            "algorithm": to_dict(self.algorithm) if dataclasses.is_dataclass(self.algorithm)
            else {},
            "decoder": {"name": self.decoder_name, "options": to_dict(self.decoder.options)},
            "preset_overrides": dict(self.preset_overrides),
        }

    @property
    def generations(self) -> int:
        """Generations to run: the run's count, unless the optimiser's settings fix their own
        (`resolve_generations`, e.g. the SGA's optional paper budget)."""
        fn = getattr(self.algorithm, "resolve_generations", None)
        return int(fn(self.run.generations)) if callable(fn) else int(self.run.generations)

    def optimizer_kwargs(self) -> dict:
        kw = dict(self.decoder.optimizer_kwargs())
        if self.dictionary is not None:
            kw["activation_options"] = self.dictionary
        return kw

    def make_optimizer(self, rng):
        return self.optimizer_class(self.algorithm, rng, **self.optimizer_kwargs())

    def make_executor(self):
        from .executors import make_executor
        return make_executor(self.run.executor, self.run.arch, self.run.threads,
                             self.run.executor_options)

    def make_evaluator(self, executor):
        from .evaluate import Evaluator
        return Evaluator(self.decoder, executor, self.morphologies, self.preset, self.metric,
                         self.run.aggregate)


def load_group(name: str) -> list:
    """The morphologies of `run.sams`: a named set or folder (load_set), else one morphology
    ('set/member', a member name, or a file) as a set of one, e.g. 'catheter_2'."""
    from taichi_softbot.errors import MorphologyError
    from taichi_softbot.library import load_morphology, load_set, set_names
    try:
        return load_set(name)
    except MorphologyError as exc:
        if Path(name).exists() or name in set_names():
            raise                       # a real set or file that cannot be read: its own error
        first = str(exc)
    try:
        return [load_morphology(name)]
    except MorphologyError:
        if "/" in name:                 # set/member: that message names the set's members
            raise
        raise ConfigError(f"run.sams: {first}, and no morphology (set member or file) of that "
                          f"name either") from None


def resolve_config(data: dict) -> ResolvedRun:
    """Check a run mapping completely (names, keys, types, ranges) and build its pieces."""
    from taichi_softbot.engines import ENGINES
    from taichi_softbot.metrics import METRICS
    from taichi_softbot.tasks import get_task

    from .decoders import make_decoder
    from .registry import DECODERS, DICTIONARIES, EXECUTORS, OPTIMIZERS

    if not isinstance(data, dict):
        raise ConfigError("a run configuration must be a mapping of sections")
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"unknown section {unknown[0]!r}; allowed: {', '.join(SECTIONS)}")
    for s in SECTIONS:
        if data.get(s) is not None and not isinstance(data[s], dict):
            raise ConfigError(f"section '{s}' must be a mapping, got {data[s]!r}")
    run = from_dict(RunSection, data.get("run") or {}, prefix="run.")

    opt_cls = OPTIMIZERS.get(run.algo)
    missing = sorted(getattr(opt_cls, "__abstractmethods__", ()))
    if missing:
        raise ConfigError(f"optimiser '{run.algo}' does not implement {', '.join(missing)} "
                          f"(the ask/tell contract of evolution.optimizer.Optimizer, "
                          f"docs/plugins.md)")
    cfg_cls = getattr(opt_cls, "config_class", None)
    algo_data = data.get("algorithm") or {}
    if cfg_cls is None:
        if algo_data:
            raise ConfigError(f"algorithm '{run.algo}' takes no settings; got "
                              f"'algorithm.{sorted(algo_data)[0]}'")
        algorithm = None
    else:
        algorithm = from_dict(cfg_cls, algo_data, prefix="algorithm.")
        pop = getattr(algorithm, "pop_size", None)
        if isinstance(pop, int) and not 1 <= pop <= MAX_POP_SIZE:
            raise ConfigError(f"algorithm.pop_size must be between 1 and {MAX_POP_SIZE}, "
                              f"got {pop}")
        inner = getattr(algorithm, "neat", None)          # neat+gradient's NEAT settings
        inner_pop = inner.get("pop_size") if isinstance(inner, dict) else None
        if isinstance(inner_pop, int) and not 1 <= inner_pop <= MAX_POP_SIZE:
            raise ConfigError(f"algorithm.neat.pop_size must be between 1 and "
                              f"{MAX_POP_SIZE}, got {inner_pop}")
        hidden = getattr(algorithm, "num_hidden", None)
        if isinstance(hidden, int) and not 0 <= hidden <= MAX_HIDDEN:
            raise ConfigError(f"algorithm.num_hidden must be between 0 and {MAX_HIDDEN}, "
                              f"got {hidden}")

    takes_dict = _accepts(opt_cls, "activation_options", explicit=True)
    dictionary = None
    if takes_dict:
        run.dict = run.dict or "fd"
        dictionary = DICTIONARIES.get(run.dict)
    elif run.dict is not None:
        raise ConfigError(f"run.dict: algorithm '{run.algo}' uses no activation dictionary; "
                          f"leave run.dict unset")

    task = get_task(run.task)
    run.preset = run.preset or task.preset
    run.sams = run.sams or task.sams
    overrides = dict(data.get("preset_overrides") or {})
    from taichi_softbot.preset import Preset
    allowed = sorted(f.name for f in dataclasses.fields(Preset) if f.name != "name")
    bad = sorted(set(overrides) - set(allowed))
    if bad:
        raise ConfigError(f"unknown key 'preset_overrides.{bad[0]}'; allowed: {', '.join(allowed)}")
    preset = task.physics(run.preset, overrides)
    ENGINES.get(preset.engine)
    metric = task.metric_for(preset, run.metric)
    METRICS.get(metric)
    run.metric = metric

    morphologies = load_group(run.sams)
    if not morphologies:
        raise ConfigError(f"run.sams: morphology set '{run.sams}' is empty")
    canvas = morphologies[0].shape
    if any(m.shape != canvas for m in morphologies):
        raise ConfigError(f"run.sams: the morphologies of '{run.sams}' do not share one canvas")
    task.check_morphologies(morphologies)

    dec = from_dict(DecoderSection, data.get("decoder") or {}, prefix="decoder.")
    decoder_name = dec.name or getattr(opt_cls, "decoder", "direct")
    DECODERS.get(decoder_name)
    decoder = make_decoder(decoder_name, canvas, dec.options)
    needs = decoder.optimizer_kwargs()
    missing = [k for k in needs if not _accepts(opt_cls, k)]
    if missing:
        raise ConfigError(f"decoder.name: decoder '{decoder_name}' needs an optimiser taking "
                          f"{', '.join(missing)}; algorithm '{run.algo}' does not (its default "
                          f"decoder is '{getattr(opt_cls, 'decoder', 'direct')}')")

    EXECUTORS.get(run.executor)
    from .executors import make_executor
    make_executor(run.executor, run.arch, run.threads, run.executor_options).close()

    return ResolvedRun(run, algorithm, opt_cls, decoder_name, decoder, preset, overrides,
                       morphologies, metric, dictionary, task)


def set_key(data: dict, dotted: str, value) -> dict:
    """data[a][b] = value for dotted key 'a.b' (in place)."""
    return set_path(data, dotted.split("."), value, ConfigError, what=f"setting '{dotted}'")


def load_run_config(path=None, overrides=(), values: dict | None = None) -> dict:
    """The raw run mapping: YAML file (optional), then `values` {dotted key: value} (command
    line options), then 'key=value' `overrides` (--set), later ones winning."""
    data = load_yaml(path) if path else {}
    for k, v in (values or {}).items():
        set_key(data, k, v)
    return apply_overrides(data, overrides)


def group_label(sams: str) -> str:
    """A file-name-safe label of `run.sams`: the name itself, or the stem of a path or of a
    'set/member' name (configs/sams/nf -> nf, authors/catheter_2 -> catheter_2)."""
    return Path(sams).stem if ("/" in sams or "\\" in sams) else sams


def default_out_dir(run: RunSection, root="runs") -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    sams = group_label(run.sams)
    parts = [run.algo] + ([run.dict] if run.dict else []) + [sams, f"s{run.seed}", stamp]
    return Path(root) / "-".join(parts)

