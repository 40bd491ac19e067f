"""`python -m evolution.experiment CONFIG.yaml`: the paper's grid of runs in one experiment folder.

    python -m evolution.experiment configs/experiments/paper.yaml
    python -m evolution.experiment configs/experiments/quick.yaml --set preset=paper-clean
    python -m evolution.experiment configs/experiments/paper.yaml --scheduler tcp://host:8786

Grid: algorithm x dictionary (CPPN optimisers only) x SAM group x seed. Every cell is a normal
run folder (`python -m evolution.run`) under EXP/runs/, listed in EXP/index.csv. Finished runs are
skipped, interrupted ones resumed from their checkpoint, so rerunning the command completes an
experiment. Afterwards every champion is simulated on all morphologies of its group
(robustness.csv), which `python -m evolution.analyze EXP` turns into the paper's report.
With `budget_steps: N` every run stops once it has simulated N pair-steps (forward and gradient,
docs/analysis.md), so that algorithms are compared at an equal budget; `generations` is then a cap.
By default the runs go in lockstep (evolution/lockstep.py): each round, the asks of all runs in
progress are one batch on one executor (local, processes with --jobs N, or dask), with the same
results as runs made alone; --no-lockstep runs them one after another (--jobs N at once).
A grid may be finished over several sittings or machines that share no disk: `--adopt DIR`
takes the finished runs of an export (`python -m evolution.export`, e.g. results/<grid>/) as
finished cells, so that only the others are run and the report covers them all.
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
import numpy as np
import yaml

from taichi_softbot.dataconf import apply_overrides, from_dict, load_yaml, to_dict
from taichi_softbot.errors import ConfigError, OneLineParser, SoftbotError, one_line, os_error_line

INDEX_COLUMNS = ["run_id", "algo", "dict", "group", "seed", "status", "generations_done",
                 "generations", "path", "error", "sim_steps"]
ROBUSTNESS_COLUMNS = ["run_id", "algo", "dict", "group", "seed", "morphology", "fitness"]


@dataclass
class ExperimentConfig:
    name: str = "experiment"
    task: str = "catheter-bend"          # taichi_softbot.tasks name
    preset: str | None = None            # null: the task's (paper)
    preset_overrides: dict = field(default_factory=dict)
    algorithms: list[str] = field(default_factory=lambda: ["neat", "hyperneat", "sga"])
    dictionaries: list[str] = field(default_factory=lambda: ["fd", "rd"])
    groups: list[str] = field(default_factory=lambda: ["nf", "nw"])
    seeds: int | list[int] = 20          # a count (seeds 0..n-1) or an explicit list
    generations: int = 200
    budget_steps: int | None = None      # stop each run at this many pair-steps (null: none)
    pop_size: int = 50                   # for optimisers with a pop_size setting
    metric: str | None = None            # null: the task's, else the preset's
    algorithm: dict = field(default_factory=dict)   # per-algorithm settings: {neat: {...}}
    out: str | None = None               # null: experiments/<name>
    lockstep: bool = True                # step the runs together, one batch per round
    executor: str = "local"              # where batches are evaluated (EXECUTORS)
    executor_options: dict = field(default_factory=dict)   # e.g. {scheduler: tcp://...}
    arch: str = "cpu"                    # Taichi backend of the evaluation

    def check(self) -> None:
        if self.generations < 1 or self.pop_size < 1:
            raise ConfigError("generations and pop_size must be >= 1")
        if self.budget_steps is not None and self.budget_steps < 1:
            raise ConfigError(f"budget_steps must be >= 1 or null, got {self.budget_steps}")
        if isinstance(self.seeds, int) and self.seeds < 1:
            raise ConfigError(f"seeds must be >= 1 (a count) or a list, got {self.seeds}")
        for k in ("algorithms", "groups"):
            if not getattr(self, k):
                raise ConfigError(f"{k} must not be empty")
        bad = sorted(set(self.algorithm) - set(self.algorithms))
        if bad:
            raise ConfigError(f"algorithm.{bad[0]}: not one of the grid's algorithms "
                              f"({', '.join(self.algorithms)})")

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)


@dataclass
class Cell:
    algo: str
    dict: str | None
    group: str
    seed: int

    @property
    def run_id(self) -> str:
        from .config import group_label
        return f"{self.algo}-{self.dict or 'none'}-{group_label(self.group)}-s{self.seed:02d}"


def uses_dictionary(algo: str) -> bool:
    from .config import _accepts
    from .registry import OPTIMIZERS
    return _accepts(OPTIMIZERS.get(algo), "activation_options", explicit=True)


def takes_pop_size(algo: str) -> bool:
    """Whether the optimiser's settings have a pop_size (`gradient` has none: one vector)."""
    import dataclasses

    from .registry import OPTIMIZERS
    cls = getattr(OPTIMIZERS.get(algo), "config_class", None)
    return (cls is not None and dataclasses.is_dataclass(cls)
            and "pop_size" in {f.name for f in dataclasses.fields(cls)})


def grid(cfg: ExperimentConfig) -> list[Cell]:
    cells = []
    for algo in cfg.algorithms:
        dicts = cfg.dictionaries if uses_dictionary(algo) else [None]
        for d in dicts:
            for group in cfg.groups:
                for seed in cfg.seed_list:
                    cells.append(Cell(algo, d, group, seed))
    return cells


def run_config(cfg: ExperimentConfig, cell: Cell, threads: int | None) -> dict:
    """The run mapping of one cell, as `python -m evolution.run --config` reads it."""
    run = {"task": cfg.task, "algo": cell.algo, "generations": cfg.generations,
           "seed": cell.seed, "sams": cell.group}
    if cfg.preset is not None:
        run["preset"] = cfg.preset
    if cell.dict:
        run["dict"] = cell.dict
    if cfg.metric:
        run["metric"] = cfg.metric
    if threads:
        run["threads"] = threads
    if cfg.budget_steps is not None:
        run["budget_steps"] = cfg.budget_steps
    if cfg.executor != "local" or cfg.executor_options:
        run["executor"] = cfg.executor
        run["executor_options"] = dict(cfg.executor_options)
    if cfg.arch != "cpu":
        run["arch"] = cfg.arch
    algorithm = {"pop_size": cfg.pop_size} if takes_pop_size(cell.algo) else {}
    algorithm.update(cfg.algorithm.get(cell.algo, {}))
    return {"run": run, "algorithm": algorithm, "preset_overrides": dict(cfg.preset_overrides)}


class Experiment:
    """An experiment folder: its config, the grid's run folders, the index and robustness."""

    def __init__(self, cfg: ExperimentConfig, path: Path, allow_pickle: bool = False):
        self.cfg = cfg
        self.path = Path(path)
        self.cells = grid(cfg)
        self.allow_pickle = allow_pickle   # read (and resume) runs' pickled checkpoints
        self.lockstep_batches: list[int] = []

    def run_dir(self, cell: Cell) -> Path:
        return self.path / "runs" / cell.run_id

    def _state(self, cell: Cell) -> dict:
        """A cell's checkpoint ({} when it has none); an unreadable one is a StoreError that
        names it, never progress 0."""
        from .store import RunStore
        return RunStore(self.run_dir(cell)).read_checkpoint(
            allow_pickle=self.allow_pickle) or {}

    def progress_of(self, cell: Cell) -> int:
        """Generations finished (checkpointed) by a cell's run; 0 when it never started."""
        return int(self._state(cell).get("generation", 0))

    def steps_of(self, cell: Cell) -> int | None:
        """Pair-steps simulated by a cell's run (checkpointed); None when not counted."""
        state = self._state(cell)
        return state.get("sim_steps") if state else 0

    def finished(self, cell: Cell) -> bool:
        """All generations run, or the step budget used up."""
        state = self._state(cell)
        if int(state.get("generation", 0)) >= self.cfg.generations:
            return True
        used = state.get("sim_steps")
        return bool(state) and self.cfg.budget_steps is not None and used is not None \
            and used >= self.cfg.budget_steps

    def adopt(self, export: Path) -> int:
        """Take the finished runs of an export (evolution.export) as finished cells of this
        grid; returns how many were adopted. A run is taken only when its config is the one
        this grid makes for the cell and its history holds all generations; it keeps no
        optimiser state, so it cannot run further (a larger `generations` is refused)."""
        import json
        import shutil

        from .config import resolve_config
        from .export import RUN_FILES
        from .store import RunStore
        export = Path(export)
        if not (export / "runs").is_dir():
            raise ConfigError(f"--adopt {export}: not an export (no runs/ folder)")
        plan = []                      # every run checked before any is copied
        for cell in self.cells:
            src, dst = export / "runs" / cell.run_id, self.run_dir(cell)
            if not (src / "champion.json").is_file() or self.finished(cell):
                continue
            if RunStore(dst).holds_run() and self.progress_of(cell) > 0:
                continue                       # a run in progress here is not replaced
            try:
                theirs = load_yaml(src / "config.yaml")
                history = RunStore(src).read_history()
            except (SoftbotError, OSError) as exc:
                raise ConfigError(f"--adopt {src}: {one_line(exc)}") from None
            try:
                champ = json.loads((src / "champion.json").read_text())
            except (OSError, ValueError) as exc:
                raise ConfigError(f"--adopt {src}/champion.json: unreadable "
                                  f"({type(exc).__name__})") from None
            if not isinstance(theirs, dict):
                raise ConfigError(f"--adopt {src}/config.yaml: not a run config")
            if not isinstance(champ, dict) or not isinstance(champ.get("genome"), dict):
                raise ConfigError(f"--adopt {src}/champion.json: no champion genome")
            ours = resolve_config(run_config(self.cfg, cell, None)).to_dict()
            if _grid_keys(theirs) != _grid_keys(ours):
                raise ConfigError(f"--adopt {src}: made by another grid (its config differs "
                                  f"from this grid's for {cell.run_id})")
            if len(history) != self.cfg.generations:
                continue                       # partial in the export: run it here afresh
            try:
                last = history[-1].get("sim_steps")
                steps = int(float(last)) if last not in (None, "", "nan") else None
            except ValueError:
                raise ConfigError(f"--adopt {src}/history.csv: sim_steps {last!r} is not a "
                                  f"count") from None
            plan.append((src, dst, steps))
        for src, dst, steps in plan:
            if dst.exists():
                shutil.rmtree(dst)
            dst.mkdir(parents=True)
            for name in RUN_FILES + ("champion.json",):
                if (src / name).is_file():
                    shutil.copyfile(src / name, dst / name)
            RunStore(dst).write_checkpoint({"generation": self.cfg.generations,
                                            "sim_steps": steps, "adopted_from": str(src)})
        return len(plan)

    def check(self) -> None:
        """Resolve one run config per (algo, dict, group) so bad names fail before any work."""
        from .config import resolve_config
        seen = set()
        for cell in self.cells:
            key = (cell.algo, cell.dict, cell.group)
            if key not in seen:
                seen.add(key)
                resolve_config(run_config(self.cfg, cell, None))

    def write_index(self, errors: dict) -> list[dict]:
        rows = []
        for cell in self.cells:
            done = self.progress_of(cell)
            steps = self.steps_of(cell)
            if cell.run_id in errors:
                status = "failed"
            elif self.finished(cell):
                status = "done"
            elif done > 0 or self.run_dir(cell).exists():
                status = "partial"
            else:
                status = "missing"
            rows.append({"run_id": cell.run_id, "algo": cell.algo, "dict": cell.dict or "none",
                         "group": cell.group, "seed": cell.seed, "status": status,
                         "generations_done": done, "generations": self.cfg.generations,
                         "path": str(Path("runs") / cell.run_id),
                         "error": errors.get(cell.run_id, ""),
                         "sim_steps": "" if steps is None else steps})
        _write_csv(self.path / "index.csv", INDEX_COLUMNS, rows)
        return rows

    def _run_cell(self, cell: Cell, threads: int | None, in_process: bool) -> str | None:
        """Start or resume one run; returns an error line, or None on success."""
        rd = self.run_dir(cell)
        if rd.joinpath("config.yaml").is_file():
            argv = ["--resume", str(rd), "--quiet"] + [
                a for k, v in self.resume_changes(threads).items()
                for a in (_RESUME_FLAGS[k], str(v))]
            if self.allow_pickle:
                argv.append("--allow-pickle")
        else:
            cfg_path = self.path / "configs" / f"{cell.run_id}.yaml"
            cfg_path.parent.mkdir(parents=True, exist_ok=True)
            cfg_path.write_text(yaml.safe_dump(run_config(self.cfg, cell, threads),
                                               sort_keys=False))
            if rd.exists() and not any(rd.iterdir()):
                rd.rmdir()
            argv = ["--config", str(cfg_path), "--out", str(rd), "--quiet"]
        if in_process:
            from .run import main as run_main
            err = io.StringIO()
            old, sys.stderr = sys.stderr, err
            try:
                code = run_main(argv)
            finally:
                sys.stderr = old
            text = err.getvalue()
        else:
            p = subprocess.run([sys.executable, "-m", "evolution.run", *argv],
                               capture_output=True, text=True)
            code, text = p.returncode, p.stderr
        if code == 130:
            raise KeyboardInterrupt
        if code != 0:
            lines = [ln for ln in text.strip().splitlines() if ln.strip()]
            return (lines[-1] if lines else f"exit code {code}")[:300]
        return None

    def resume_changes(self, threads: int | None) -> dict:
        """The keys a resumed run takes from the grid (run.generations, ... dotted)."""
        ch = {"run.generations": self.cfg.generations}
        if self.cfg.budget_steps is not None:
            ch["run.budget_steps"] = self.cfg.budget_steps
        ch["run.executor"] = self.cfg.executor
        ch["run.arch"] = self.cfg.arch
        for k in ("workers", "scheduler"):
            if self.cfg.executor_options.get(k) is not None:
                ch[f"run.executor_options.{k}"] = self.cfg.executor_options[k]
        if threads:
            ch["run.threads"] = threads
        return ch

    def open_run(self, cell: Cell, threads: int | None):
        """The Run of a cell in this process, fresh or at its checkpoint (evolution.run)."""
        from .run import new_run, reopen_run
        rd = self.run_dir(cell)
        if rd.joinpath("config.yaml").is_file():
            return reopen_run(rd, self.resume_changes(threads), quiet=True,
                              allow_pickle=self.allow_pickle)
        if rd.exists() and not any(rd.iterdir()):
            rd.rmdir()
        data = run_config(self.cfg, cell, threads)
        data["run"]["out"] = str(rd)
        return new_run(data, quiet=True)

    def grid_executor(self, jobs: int):
        """The executor of a lockstep grid: the configured one; `processes` with `jobs` workers
        for --jobs N > 1 on the default local executor."""
        from .executors import make_executor
        name, opts = self.cfg.executor, dict(self.cfg.executor_options)
        if jobs > 1 and name == "local":
            name, opts = "processes", {"workers": jobs}
        return make_executor(name, self.cfg.arch, None, opts)

    def _run_lockstep(self, todo: list, jobs: int, errors: dict) -> None:
        from .lockstep import Lockstep, one_line
        runs = {}
        for c in todo:
            try:
                runs[c.run_id] = self.open_run(c, None)
            except SoftbotError as exc:
                errors[c.run_id] = one_line(exc)
        executor = self.grid_executor(jobs)
        step = Lockstep(runs, executor)
        self.lockstep_batches = step.batches      # pairs per round (tests, benchmarks)
        try:
            errors.update(step.loop())
        finally:
            executor.close()

    def run(self, jobs: int = 1, quiet: bool = False) -> list[dict]:
        if self.path.exists() and not self.path.is_dir():
            raise ConfigError(f"{self.path}: exists and is not a folder")
        for c in self.cells:               # an unreadable checkpoint stops before any work
            self._state(c)
        self.path.mkdir(parents=True, exist_ok=True)
        (self.path / "experiment.yaml").write_text(yaml.safe_dump(to_dict(self.cfg),
                                                                  sort_keys=False))
        todo = [c for c in self.cells if not self.finished(c)]
        total = len(self.cells) * self.cfg.generations
        errors: dict[str, str] = {}
        if not quiet:
            how = (f"in lockstep on executor '{self.cfg.executor}'" if self.cfg.lockstep
                   else f"with {jobs} job(s)")
            print(f"{self.path}: {len(self.cells)} runs, {len(self.cells) - len(todo)} already "
                  f"finished, {len(todo)} to run {how}", file=sys.stderr)
        stop = threading.Event()

        budget = self.cfg.budget_steps

        def report():
            t0 = time.time()
            while not stop.wait(1.0):
                try:
                    line = progress(t0)
                except SoftbotError:         # a checkpoint caught mid-change: next second
                    continue
                print(line, end="", file=sys.stderr, flush=True)

        def progress(t0):
            runs = sum(self.finished(c) for c in self.cells)
            if budget is None:
                done = sum(self.progress_of(c) for c in self.cells)
                what = f"{done}/{total} generations"
            else:
                done = sum(min(self.steps_of(c) or 0, budget) for c in self.cells)
                what = f"{done}/{len(self.cells) * budget} pair-steps"
            return f"\r[{runs}/{len(self.cells)} runs, {what}, {time.time() - t0:.0f} s]"

        reporter = threading.Thread(target=report, daemon=True)
        if not quiet:
            reporter.start()
        threads = max(1, (os.cpu_count() or 1) // jobs) if jobs > 1 else None
        try:
            if self.cfg.lockstep:
                self._run_lockstep(todo, jobs, errors)
            elif jobs <= 1:
                for c in todo:
                    e = self._run_cell(c, threads, in_process=True)
                    if e:
                        errors[c.run_id] = e
            else:
                with ThreadPoolExecutor(jobs) as pool:
                    for c, e in zip(todo, pool.map(lambda c: self._run_cell(c, threads, False),
                                                   todo)):
                        if e:
                            errors[c.run_id] = e
        finally:
            stop.set()
            if not quiet and reporter.is_alive():
                reporter.join()
                print(file=sys.stderr)
            rows = self.write_index(errors)
        self.robustness(quiet=quiet)
        if not quiet:
            counts = {s: sum(r["status"] == s for r in rows) for s in
                      ("done", "partial", "missing", "failed")}
            print(f"{self.path}: " + ", ".join(f"{v} {k}" for k, v in counts.items() if v),
                  file=sys.stderr)
            for rid, e in errors.items():
                print(f"  {rid}: {e}", file=sys.stderr)
        return rows

    def robustness(self, quiet: bool = True) -> Path:
        """Simulate every finished run's champion on all morphologies of its group."""
        import json

        from taichi_softbot import Simulator

        from taichi_softbot.tasks import get_task

        from .config import load_group
        from .store import morphology_keys

        task = get_task(self.cfg.task)
        preset = task.physics(self.cfg.preset, self.cfg.preset_overrides)
        metric = task.metric_for(preset, self.cfg.metric)
        sim = Simulator(preset, arch=self.cfg.arch)
        rows = []
        for group in self.cfg.groups:
            morphs = load_group(group)
            keys = morphology_keys(morphs)
            cells = [c for c in self.cells if c.group == group
                     and (self.run_dir(c) / "champion.json").is_file()]
            batch_m, batch_p, owners = [], [], []
            for c in cells:
                champ = json.loads((self.run_dir(c) / "champion.json").read_text())
                stored = champ.get("phases") or {}
                if not all(k in stored for k in keys):    # an export drops them: decode
                    from .transfer import Champion
                    decoded = Champion(self.run_dir(c)).phases(morphs)
                    stored = dict(zip(keys, decoded))
                for k, m in zip(keys, morphs):
                    batch_m.append(m)
                    batch_p.append(np.asarray(stored[k], dtype=np.float64))
                    owners.append((c, k))
            if not batch_m:
                continue
            fit = sim.run(batch_m, np.stack(batch_p)).fitness(metric)
            for (c, k), f in zip(owners, fit):
                rows.append({"run_id": c.run_id, "algo": c.algo, "dict": c.dict or "none",
                             "group": group, "seed": c.seed, "morphology": k,
                             "fitness": "nan" if not math.isfinite(f) else repr(float(f))})
        out = self.path / "robustness.csv"
        _write_csv(out, ROBUSTNESS_COLUMNS, rows)
        return out


_RESUME_FLAGS = {"run.generations": "--generations", "run.budget_steps": "--budget-steps",
                 "run.executor": "--executor", "run.arch": "--arch", "run.threads": "--threads",
                 "run.executor_options.workers": "--workers",
                 "run.executor_options.scheduler": "--scheduler"}


def _grid_keys(config: dict) -> dict:
    """A run config without the keys that may differ between machines (out, threads, where
    evaluation ran), which change no result."""
    import copy
    c = copy.deepcopy(config)
    run = c.get("run", {})
    for k in ("out", "threads", "executor", "executor_options", "arch", "quiet"):
        run.pop(k, None)
    return c


def _write_csv(path: Path, columns, rows) -> None:
    from .store import atomic_write_bytes
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def load_experiment_config(path, overrides=()) -> ExperimentConfig:
    data = apply_overrides(load_yaml(path), overrides)
    data.setdefault("name", Path(path).stem)
    return from_dict(ExperimentConfig, data)


_Parser = OneLineParser


def main(argv=None) -> int:
    ap = _Parser(prog="python -m evolution.experiment", description=__doc__,
                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", help="experiment YAML (configs/experiments/paper.yaml)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="worker processes of a lockstep grid (executor processes); without "
                         "lockstep: runs at once, each its own process")
    step = ap.add_mutually_exclusive_group()
    step.add_argument("--lockstep", dest="lockstep", action="store_true", default=None,
                      help="step all runs together, one batch per round (the default; "
                           "config key lockstep)")
    step.add_argument("--no-lockstep", dest="lockstep", action="store_false",
                      help="one run after another (or --jobs N at once)")
    ap.add_argument("--executor", help="where batches are evaluated: local (default), "
                                       "processes, dask")
    ap.add_argument("--workers", type=int, help="worker processes of processes/dask "
                                                "(executor_options.workers)")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="Dask scheduler address or scheduler file (executor_options.scheduler);"
                         " implies --executor dask")
    ap.add_argument("--arch", help="Taichi backend of the evaluation: cpu (default), cuda, ...")
    ap.add_argument("--out", help="experiment folder; default experiments/<name>")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override an experiment key, e.g. --set preset=paper-clean")
    ap.add_argument("--allow-pickle", action="store_true",
                    help="also read and resume runs' pickled checkpoint.pkl files of older "
                         "folders (unpickling runs code from the file: only files you trust)")
    ap.add_argument("--adopt", metavar="EXPORT", action="append", default=[],
                    help="take the finished runs of an export (results/<grid>/) as finished "
                         "cells, so that a grid is completed over several sittings")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        if a.jobs < 1:
            raise ConfigError(f"--jobs must be >= 1, got {a.jobs}")
        sets = list(a.set)
        if a.lockstep is not None:
            sets.append(f"lockstep={'true' if a.lockstep else 'false'}")
        if a.scheduler and not a.executor:
            a.executor = "dask"
        for key, v in (("executor", a.executor), ("arch", a.arch),
                       ("executor_options.workers", a.workers),
                       ("executor_options.scheduler", a.scheduler)):
            if v is not None:
                sets.append(f"{key}={v}")
        cfg = load_experiment_config(a.config, sets)
        out = Path(a.out or cfg.out or Path("experiments") / cfg.name)
        exp = Experiment(cfg, out, allow_pickle=a.allow_pickle)
        exp.check()
        for src in a.adopt:
            n = exp.adopt(Path(src))
            if not a.quiet:
                print(f"{src}: {n} finished run(s) adopted", file=sys.stderr)
        rows = exp.run(jobs=a.jobs, quiet=a.quiet)
    except SoftbotError as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    return 0 if all(r["status"] == "done" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
