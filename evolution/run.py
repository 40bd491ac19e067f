"""`python -m evolution.run` (`softbot-evolve`): evolve controllers for one seed, resumably.

    python -m evolution.run --algo neat --dict fd            # the paper's experiment, seed 0
    python -m evolution.run --config my.yaml --set algorithm.pop_size=20 --seed 3
    python -m evolution.run --resume runs/neat-fd-authors-s0-20261212-201500
    python -m evolution.run --algo gradient --sams catheter_2 --budget-steps 13200
    python -m evolution.run --task locomotion --algo neat --dict fd --sams walkers-basic

Data flow, one way: optimiser.need and optimiser.ask() -> genomes -> decoder -> phases
[P, M, nx, ny, nz] -> executor (one simulator batch; value_and_grad where the need asks for
gradients) -> mean fitness (and its gradient) over the morphologies -> optimiser.tell() -> run
store. A generation is the population's ask and any asks the optimiser makes within it.
One `np.random.default_rng(seed)` is the only source of randomness, and a checkpoint after
every generation holds its state, so a resumed run ends exactly as an uninterrupted one.
Every history row carries the cumulative pair-steps simulated (forward and gradient,
docs/analysis.md); with run.budget_steps the run stops after the generation that reaches it.
Exit codes: 0 done (or already finished), 2 bad input (one line on stderr), 130 interrupted.
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from taichi_softbot.errors import OneLineParser, SoftbotError, one_line, os_error_line

from .config import ResolvedRun, default_out_dir, load_run_config, resolve_config, set_key
from .optimizer import Evaluation
from .progress import ProgressBar
from .store import RunStore, StoreError, fitness_stats


class _DeferInterrupt:
    """Hold Ctrl-C while the store is written, then raise it, so files stay consistent."""

    def __enter__(self):
        self.hit = False
        self.old = None
        if threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, *_):
        self.hit = True

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        if self.hit and exc[0] is None:
            raise KeyboardInterrupt
        return False


class Run:
    """One evolution run in one folder: start fresh or from its checkpoint, then `loop`."""

    def __init__(self, resolved: ResolvedRun, store: RunStore, quiet: bool = False):
        self.cfg = resolved
        self.store = store
        self.quiet = quiet
        self.rng = np.random.default_rng(resolved.run.seed)
        self.optimizer = resolved.make_optimizer(self.rng)
        self.generation = 0             # next generation to evaluate
        self.best_so_far = -math.inf
        self.champion: dict | None = None
        self.sim_steps: int | None = 0  # pair-steps simulated so far; None: not counted
        self.executor = None
        self.evaluator = None

    # -- state ----------------------------------------------------------------------------
    @property
    def externals(self) -> dict:
        """Objects a checkpoint refers to by name: the run's Generator, which optimisers may
        hold (neat+gradient's NEAT), is restored as the very same object."""
        return {"run.rng": self.rng}

    def state(self) -> dict:
        return {"generation": self.generation,
                "optimizer": self.optimizer.state_dict(),
                "rng": self.rng.bit_generator.state,
                "best_so_far": self.best_so_far,
                "champion": self.champion,
                "sim_steps": self.sim_steps,
                "generations": self.cfg.generations}

    def restore(self, state: dict) -> None:
        """Continue from a checkpoint; history rows and champions beyond it are dropped."""
        self.optimizer.load_state_dict(state["optimizer"])
        self.rng.bit_generator.state = state["rng"]   # after construction: it may draw
        self.generation = int(state["generation"])
        self.best_so_far = float(state["best_so_far"])
        self.champion = state["champion"]
        self.sim_steps = state.get("sim_steps")    # absent: written before steps were counted
        self.store.remove_temp_files()
        self.store.truncate_history(self.generation)
        self.store.drop_champions_from(self.generation)

    @property
    def budget(self) -> int | None:
        return self.cfg.run.budget_steps

    @property
    def finished(self) -> bool:
        """All generations run, or the step budget used up."""
        if self.generation >= self.cfg.generations:
            return True
        return (self.budget is not None and self.sim_steps is not None
                and self.sim_steps >= self.budget)

    def _check_budget(self) -> None:
        if self.budget is not None and self.sim_steps is None:
            raise StoreError(f"{self.store.path}: run.budget_steps needs the simulated steps "
                             f"counted, and this run's are not (a checkpoint from before step "
                             f"accounting, or a gradient runner that does not report its steps)")

    # -- one generation -------------------------------------------------------------------
    def _champion(self, g: int, genomes, result, phases):
        """(record, nodes, connections) of the best genome of a population's evaluation
        (record None when every evaluation failed); taken before the optimiser is told."""
        opt = self.optimizer
        fit = np.asarray(result.fitness, dtype=np.float64)
        if not np.isfinite(fit).any():
            return None, None, None
        ib = int(np.nanargmax(np.where(np.isfinite(fit), fit, np.nan)))
        gs = opt.genome_stats(genomes[ib])
        nodes, connections = gs.get("nodes"), gs.get("connections")
        record = self.store.champion_record(
            g, fit[ib], opt.genome_to_dict(genomes[ib]), phases[ib], self.cfg.morphologies,
            result.pair_fitness[ib],
            extra={"index": ib, "nodes": nodes, "connections": connections})
        return record, nodes, connections

    def step(self) -> dict:
        """Evaluate one generation on the run's executor and write history, champions and the
        checkpoint (in that order). Returns the history row."""
        gen = self.generation_steps()
        try:
            task = next(gen)
            while True:
                task = gen.send(self.executor.evaluate(task))
        except StopIteration as done:
            return done.value

    def generation_steps(self):
        """One generation as a coroutine: yields the EvaluationTask of each ask (the population,
        then any evaluations the optimiser asks within the generation) and is sent its
        EvaluationResult; then writes history, champions and the checkpoint and returns the
        history row. `step` drives it with the run's executor; a grid in lockstep drives many
        runs' coroutines with one batch per round (evolution.lockstep)."""
        opt, g = self.optimizer, self.generation
        told = opt.generation
        t0 = time.perf_counter()
        steps: int | None = 0            # pair-steps of this generation, as evaluated
        population = None
        while population is None or opt.generation == told:
            need = opt.need
            if population is None and not need.population:
                raise SoftbotError(f"optimiser '{opt.name}' began a generation with an ask "
                                   f"that is not a population (Need.population False)")
            genomes = list(opt.ask())
            task, phases = self.evaluator.task(genomes, opt, need)
            result = yield task
            n = result.total_sim_steps
            steps = None if steps is None or n is None else steps + n
            if population is None:
                population = (len(genomes), result, self._champion(g, genomes, result, phases))
            opt.tell(Evaluation(result.fitness, result.grad, phases))
        eval_time = time.perf_counter() - t0
        n_evals, result, (record, nodes, connections) = population
        if self.sim_steps is not None:
            self.sim_steps = None if steps is None else self.sim_steps + steps
        stats = fitness_stats(result.fitness)
        opt_stats = opt.stats()                 # figures of the generation just told
        species = opt_stats.get("species")
        refined = opt_stats.get("refined_fitness")
        refined = float(refined) if refined is not None and math.isfinite(refined) else None
        new_best = math.isfinite(stats["best"]) and stats["best"] > self.best_so_far
        if new_best:
            self.best_so_far = stats["best"]
            self.champion = record
        offer = opt.offered_champion()          # a phase array beside the population
        if offer is not None and offer[1] > self.best_so_far:
            genome = opt.best[0]
            gs = opt.genome_stats(genome) if genome is not None else {}
            self.best_so_far = offer[1]
            self.champion = self.store.champion_record(
                g, offer[1], opt.genome_to_dict(genome) if genome is not None else {},
                offer[0], self.cfg.morphologies,
                extra={"refined": True, "nodes": gs.get("nodes"),
                       "connections": gs.get("connections")})
            new_best = True
        row = {"generation": g, **stats,
               "best_so_far": self.best_so_far if math.isfinite(self.best_so_far) else math.nan,
               "species": species, "nodes": nodes, "connections": connections,
               "failed": result.n_failed, "evals": n_evals,
               "sim_steps": self.sim_steps, "refined_fitness": refined,
               "eval_time_s": round(eval_time, 4),
               "evals_per_s": round(n_evals / eval_time, 2) if eval_time > 0 else None}
        with _DeferInterrupt():
            self.store.append_history(row)
            if record is not None:
                self.store.write_champion(record)
            if new_best:
                self.store.write_champion(self.champion, best=True)
            self.generation = g + 1
            self.store.write_checkpoint(self.state(), self.externals)
        return row

    def loop(self) -> int:
        """Run the remaining generations; returns the exit code (0 done, 130 interrupted)."""
        self._check_budget()
        bar = ProgressBar(self.cfg.generations, self.generation, enabled=not self.quiet)
        self.executor = self.cfg.make_executor()
        self.evaluator = self.cfg.make_evaluator(self.executor)
        try:
            while not self.finished:
                row = self.step()
                self._check_budget()
                bar.update(self.generation, self.best_so_far, row["evals_per_s"] or 0.0,
                           row["failed"])
        except KeyboardInterrupt:
            bar.close()
            if not self.quiet:
                print(f"interrupted; {self.generation} generation(s) saved. Continue with: "
                      f"python -m evolution.run --resume {self.store.path}", file=sys.stderr)
            return 130
        finally:
            self.executor.close()
        bar.close()
        if not self.quiet:
            best = (f"{self.best_so_far * 1e3:+.4f} mm" if math.isfinite(self.best_so_far)
                    else "none (every evaluation failed)")
            steps = "" if self.sim_steps is None else f", {self.sim_steps} pair-steps"
            if self.budget is not None:
                steps += f" of a budget of {self.budget}"
            print(f"done: {self.generation} generations{steps}, best fitness {best}; "
                  f"{self.store.path}", file=sys.stderr)
        return 0


# -- command line ----------------------------------------------------------------------------
_Parser = OneLineParser


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m evolution.run",
                description="Evolve soft-actuator controllers (one seed) into a run folder.")
    p.add_argument("--task", help="task (taichi_softbot.tasks: catheter-bend, locomotion, "
                                  "plugins); default catheter-bend")
    p.add_argument("--algo", help="optimiser (evolution.registry.OPTIMIZERS); default neat")
    p.add_argument("--dict", dest="dictionary",
                   help="activation dictionary of CPPN optimisers (fd, rd, ...); default fd")
    p.add_argument("--config", metavar="FILE.yaml", help="run configuration (YAML)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, dotted (algorithm.pop_size=20); repeatable")
    p.add_argument("--generations", type=int, metavar="N", help="default 200")
    p.add_argument("--budget-steps", type=int, metavar="N",
                   help="stop once N pair-steps are simulated (run.budget_steps; forward and "
                        "gradient, docs/analysis.md); default no budget")
    p.add_argument("--pop-size", type=int, metavar="N",
                   help="algorithm.pop_size; default the optimiser's (50)")
    p.add_argument("--seed", type=int, metavar="N", help="default 0")
    p.add_argument("--sams", help="morphology set name or folder; default the task's "
                                  "(authors)")
    p.add_argument("--preset", help="physics preset name or YAML; default the task's (paper)")
    p.add_argument("--metric", help="fitness metric; default the task's, else the preset's "
                                    "(dz)")
    p.add_argument("--executor", help="executor (local, processes, dask); default local")
    p.add_argument("--workers", type=int,
                   help="worker processes of the processes/dask executors "
                        "(run.executor_options.workers)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler of the dask executor, e.g. tcp://host:8786 "
                        "(run.executor_options.scheduler); default a local cluster")
    p.add_argument("--out", metavar="DIR",
                   help="run folder; default runs/<algo>-<dict>-<sams>-s<seed>-<timestamp>")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its checkpoint")
    p.add_argument("--arch", help="Taichi backend: cpu (default), cuda, vulkan, metal, gpu")
    p.add_argument("--threads", type=int, metavar="N",
                   help="CPU threads of the Taichi runtime (of each worker, with processes/dask)")
    p.add_argument("--allow-pickle", action="store_true",
                   help="with --resume: also read a pickled checkpoint.pkl of an older run "
                        "folder (unpickling runs code from the file: only for files you trust)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    return p


_FLAG_KEYS = {"task": "run.task", "algo": "run.algo", "dictionary": "run.dict", "generations": "run.generations",
              "budget_steps": "run.budget_steps",
              "pop_size": "algorithm.pop_size", "seed": "run.seed", "sams": "run.sams",
              "preset": "run.preset", "metric": "run.metric", "executor": "run.executor",
              "out": "run.out", "arch": "run.arch", "threads": "run.threads",
              "workers": "run.executor_options.workers",
              "scheduler": "run.executor_options.scheduler"}
# may change when a run is resumed (the result does not depend on where it is evaluated)
_RESUMABLE = ("generations", "budget_steps", "executor", "arch", "threads", "workers",
              "scheduler")


def _flag_values(args) -> dict:
    return {key: getattr(args, a) for a, key in _FLAG_KEYS.items() if getattr(args, a) is not None}


def new_run(data: dict, quiet: bool = False) -> Run:
    """A fresh run of the run mapping `data` in its folder (created; refused if it already
    holds a run), ready for `loop`."""
    resolved = resolve_config(data)
    out = Path(resolved.run.out) if resolved.run.out else default_out_dir(resolved.run)
    resolved.run.out = str(out)
    store = RunStore(out)
    if store.holds_run():  # checked before the optimiser is built
        raise StoreError(f"{out} already holds a run; continue it with --resume {out} "
                         f"or choose another --out")
    run = Run(resolved, store, quiet)
    store.create(resolved.to_dict())
    return run


def reopen_run(path, changes: dict | None = None, quiet: bool = False,
               allow_pickle: bool = False) -> Run:
    """The run in folder `path` at its checkpoint (or from the start when it was killed before
    its first generation ended), with `changes` {dotted key: value} of the keys that may change
    on resume (_RESUMABLE; run.executor_options is replaced when run.executor changes), written
    to config.yaml unless the run is already finished. A pickled checkpoint of an older run
    is read only with `allow_pickle`."""
    store = RunStore(path)
    if not store.path.is_dir():
        raise StoreError(f"--resume {path}: no such run folder")
    data = store.read_config()
    changes = dict(changes or {})
    if "run.executor" in changes and changes["run.executor"] != data.get("run", {}).get(
            "executor", "local"):
        data.setdefault("run", {})["executor_options"] = {}
    for key, value in changes.items():
        set_key(data, key, value)
    data.setdefault("run", {})["out"] = str(store.path)
    resolved = resolve_config(data)
    run = Run(resolved, store, quiet)
    state = store.read_checkpoint(run.externals, allow_pickle=allow_pickle)
    if state is not None and "adopted_from" in state:
        raise StoreError(f"{store.path}: a finished run adopted from {state['adopted_from']} "
                         f"without its optimiser state; it cannot be resumed or extended")
    if state is not None:
        gen = state.get("generation")
        if type(gen) is not int or gen < 0:       # restore drops history rows from it on
            raise StoreError(f"{store.path}: the checkpoint's generation is {gen!r}, not a "
                             f"count of generations")
        try:
            run.restore(state)
        except SoftbotError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            raise StoreError(f"{store.checkpoint_path}: the checkpoint does not fit this run "
                             f"({type(exc).__name__}: {exc})".splitlines()[0]) from None
    else:  # killed before the first generation finished: start over in the same folder
        store.remove_temp_files()
        store.truncate_history(0)
        store.drop_champions_from(0)
    run._check_budget()                    # before the new settings are written
    if changes and not run.finished:
        store.write_config(resolved.to_dict())
    return run


def start_run(args) -> int:
    run = new_run(load_run_config(args.config, args.overrides, _flag_values(args)), args.quiet)
    if not args.quiet:
        print(f"run folder: {run.store.path}", file=sys.stderr)
    return run.loop()


def resume_run(args) -> int:
    bad = [a for a in _FLAG_KEYS if getattr(args, a) is not None and a not in _RESUMABLE]
    if args.config or args.overrides or bad:
        what = "--config" if args.config else ("--set" if args.overrides
                                                else "--" + bad[0].replace("_", "-"))
        raise StoreError(f"--resume continues a run with its saved config.yaml; {what} cannot "
                         f"change it (allowed with --resume: --generations, --budget-steps, "
                         f"--executor, --arch, --threads, --workers, --scheduler)")
    changes = {_FLAG_KEYS[a]: getattr(args, a) for a in _RESUMABLE if getattr(args, a) is not None}
    run = reopen_run(args.resume, changes, args.quiet, allow_pickle=args.allow_pickle)
    store = run.store
    if run.finished:
        if not args.quiet:
            used = (f", {run.sim_steps} of a budget of {run.budget} pair-steps"
                    if run.budget is not None else "")
            print(f"{store.path}: the run is already finished ({run.generation} of "
                  f"{run.cfg.generations} generations{used}); nothing to do", file=sys.stderr)
        return 0
    if not args.quiet:
        print(f"resuming {store.path} at generation {run.generation}", file=sys.stderr)
    return run.loop()


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return resume_run(args) if args.resume else start_run(args)
    except SoftbotError as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:   # a path that cannot be read or written (the store keeps what is done)
        print(f"error: {os_error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before the first generation started
        print("interrupted before the run started", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
