"""Morphology evolution with age-fitness Pareto optimisation (AFPO), to make the NF/NW SAM groups.

The paper's "nine fittest" and "nine worst" morphologies came from an earlier morphology study
(3000 generations with niching) and were never published. This module makes our own,
reproducibly: the material of every core voxel is evolved (the passive shell is kept) under a
fixed reference controller, fitness = yz displacement of the free end as in that study, and AFPO
(Schmidt & Lipson 2011: each generation adds one random newcomer; selection keeps the Pareto
front of (fitness high, age low)) keeps diversity.

    python -m evolution.morphology_search --seed 1 --generations 150 --out configs/sams
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from taichi_softbot.errors import SoftbotError
from taichi_softbot.materials import ACTIVE, EMPTY, PASSIVE
from taichi_softbot.morphology import DEFAULT_SHAPE, Morphology

CORE_MATERIALS = (EMPTY, PASSIVE, ACTIVE)


@dataclass
class AFPOConfig:
    pop_size: int = 30
    generations: int = 150
    mutation_rate: float = 0.02       # per core voxel, at least one voxel changes per child
    init_probs: tuple[float, float, float] = (0.2, 0.3, 0.5)   # empty, passive, active
    canvas: tuple[int, int, int] = DEFAULT_SHAPE
    reference_phase: float = 0.0      # cycles, the fixed controller: one phase for every voxel
    preset: str = "paper"
    metric: str = "yz_distance"
    seed: int = 1


@dataclass
class Individual:
    core: np.ndarray
    age: int = 0
    fitness: float = float("nan")
    uid: int = 0


def repair(m: Morphology) -> Morphology:
    """Clear voxels not face-connected to the fixed region (they would float away)."""
    mats = m.materials.copy()
    mats[m.filled & ~m.attached()] = EMPTY
    return m.copy(materials=mats)


def core_to_morphology(core: np.ndarray, canvas=DEFAULT_SHAPE, name: str = "") -> Morphology:
    return repair(Morphology.with_shell(core, shape=canvas, name=name))


def pareto_rank(fitness: np.ndarray, age: np.ndarray) -> np.ndarray:
    """Front index of each point for (maximise fitness, minimise age); NaN fitness is worst."""
    f = np.where(np.isfinite(fitness), fitness, -np.inf)
    n = len(f)
    # i dominates j: f_i >= f_j and age_i <= age_j, one of them strict
    ge = (f[:, None] >= f[None, :]) & (age[:, None] <= age[None, :])
    gt = (f[:, None] > f[None, :]) | (age[:, None] < age[None, :])
    dom = ge & gt
    rank = np.full(n, -1)
    remaining = np.ones(n, dtype=bool)
    r = 0
    while remaining.any():
        dominated = (dom[remaining][:, remaining]).any(axis=0)
        front = np.flatnonzero(remaining)[~dominated]
        rank[front] = r
        remaining[front] = False
        r += 1
    return rank


class AFPO:
    """Ask/tell AFPO over core material arrays; knows nothing of physics."""

    def __init__(self, config: AFPOConfig, rng: np.random.Generator):
        self.config = config
        self.rng = rng
        self.core_shape = tuple(n - 2 for n in config.canvas)
        self.population: list[Individual] = []
        self._pending: list[Individual] = []
        self._next_uid = 0
        self.generation = 0

    def _new(self, core, age=0) -> Individual:
        ind = Individual(core=core, age=age, uid=self._next_uid)
        self._next_uid += 1
        return ind

    def _random_core(self) -> np.ndarray:
        return self.rng.choice(np.array(CORE_MATERIALS, dtype=np.uint8), size=self.core_shape,
                               p=np.asarray(self.config.init_probs) / sum(self.config.init_probs))

    def _mutate(self, core: np.ndarray) -> np.ndarray:
        child = core.copy()
        mask = self.rng.random(core.shape) < self.config.mutation_rate
        if not mask.any():
            mask.flat[self.rng.integers(core.size)] = True
        child[mask] = self.rng.choice(np.array(CORE_MATERIALS, dtype=np.uint8), size=int(mask.sum()))
        return child

    def ask(self) -> list[np.ndarray]:
        if not self.population:
            self._pending = [self._new(self._random_core()) for _ in range(self.config.pop_size)]
        else:
            self._pending = [self._new(self._mutate(p.core), age=p.age) for p in self.population]
            self._pending.append(self._new(self._random_core()))
        return [ind.core for ind in self._pending]

    def tell(self, fitnesses) -> None:
        for ind, f in zip(self._pending, fitnesses, strict=True):
            ind.fitness = float(f)
        pool = self.population + self._pending
        for ind in pool:
            ind.age += 1
        fit = np.array([i.fitness for i in pool])
        age = np.array([i.age for i in pool])
        rank = pareto_rank(fit, age)
        f_sort = np.where(np.isfinite(fit), fit, -np.inf)
        order = np.lexsort((np.array([i.uid for i in pool]), -f_sort, rank))
        self.population = [pool[i] for i in order[: self.config.pop_size]]
        self._pending = []
        self.generation += 1


def evaluate_cores(cores, config: AFPOConfig, sim) -> np.ndarray:
    morphs = [core_to_morphology(c, config.canvas) for c in cores]
    phases = np.full((len(morphs),) + tuple(config.canvas), config.reference_phase)
    return sim.run(morphs, phases).fitness(config.metric)


def search(config: AFPOConfig, progress=None) -> AFPO:
    from taichi_softbot import Simulator
    sim = Simulator(config.preset)
    opt = AFPO(config, np.random.default_rng(config.seed))
    for g in range(config.generations):
        cores = opt.ask()
        opt.tell(evaluate_cores(cores, config, sim))
        if progress:
            best = max(i.fitness for i in opt.population if np.isfinite(i.fitness))
            progress(g, best)
    return opt


def _distinct(members: list[Individual], n: int, min_distance: int) -> list[Individual]:
    """Greedy pick, in the given order, of up to n members that differ pairwise in at least
    `min_distance` core voxels (so a group is not nine copies of one lineage)."""
    out: list[Individual] = []
    for ind in members:
        if all(int((ind.core != o.core).sum()) >= min_distance for o in out):
            out.append(ind)
            if len(out) == n:
                break
    return out


def groups(opt: AFPO, config: AFPOConfig, n: int = 9, min_distance: int = 10):
    """The n fittest and the n worst viable (simulated fine, some active voxel) morphologies of
    the final population, pairwise at least `min_distance` core voxels apart where possible."""
    viable = [i for i in opt.population if np.isfinite(i.fitness)
              and core_to_morphology(i.core, config.canvas).n_active > 0]
    viable.sort(key=lambda i: (-i.fitness, i.uid))
    if len(viable) < 2 * n:
        raise SoftbotError(f"only {len(viable)} viable morphologies; need {2 * n} "
                           f"(raise pop_size)")
    for d in range(min_distance, -1, -1):
        best = _distinct(viable, n, d)
        chosen = {i.uid for i in best}
        worst = _distinct([i for i in viable[::-1] if i.uid not in chosen], n, d)
        if len(best) == n and len(worst) == n:
            return best, worst
    raise AssertionError("unreachable: distance 0 always fills both groups")


def write_groups(opt: AFPO, config: AFPOConfig, out: Path, command: str) -> dict:
    from taichi_softbot.formats import layers_json
    from taichi_softbot.plotting import save_morphology_png
    best, worst = groups(opt, config)
    summary = {}
    for label, members in (("nf", best), ("nw", worst)):
        d = out / label
        d.mkdir(parents=True, exist_ok=True)
        for old in d.glob(f"{label}_*"):
            old.unlink()
        rows = []
        for k, ind in enumerate(members, 1):
            m = core_to_morphology(ind.core, config.canvas, name=f"{label}_{k}")
            layers_json.write(m, d / f"{label}_{k}.json")
            save_morphology_png(m, d / f"{label}_{k}.png", passive_alpha=0.06,
                                title=f"{label}_{k}: {config.metric} {ind.fitness * 1e3:.3f} mm, "
                                      f"{m.n_voxels} voxels, {m.n_active} active")
            rows.append({"name": m.name, "fitness_m": ind.fitness, "age": ind.age,
                         "voxels": m.n_voxels, "active": m.n_active})
        summary[label] = rows
        (d / "README.md").write_text(_group_readme(label, rows, config, command))
    (out / "groups.json").write_text(json.dumps({"command": command, "config": {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(config).items()},
        "groups": summary}, indent=1) + "\n")
    return summary


def _group_readme(label, rows, config, command) -> str:
    title = {"nf": "nine fittest (NF)", "nw": "nine worst viable (NW)"}[label]
    lines = [f"# SAM group `{label}`: the {title} morphologies of our own AFPO run", "",
             "Made by (reproducible: one seeded generator per run):", "", f"    {command}", "",
             f"AFPO, population {config.pop_size}, {config.generations} generations, seed "
             f"{config.seed}, preset `{config.preset}`, fitness `{config.metric}` of the free end "
             f"under the fixed reference controller (phase {config.reference_phase} cycles in every "
             "voxel); the passive shell is kept and only the 18 x 6 x 6 core evolves.", "",
             "| file | fitness (mm) | age | voxels | active | picture |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']}.json | {r['fitness_m'] * 1e3:.4f} | {r['age']} | {r['voxels']} "
                     f"| {r['active']} | ![{r['name']}]({r['name']}.png) |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m evolution.morphology_search", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--generations", type=int, default=AFPOConfig.generations)
    ap.add_argument("--pop-size", type=int, default=AFPOConfig.pop_size)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--out", default="configs/sams")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    cfg = AFPOConfig(pop_size=a.pop_size, generations=a.generations, seed=a.seed, preset=a.preset)
    command = (f"python -m evolution.morphology_search --seed {a.seed} --generations "
               f"{a.generations} --pop-size {a.pop_size} --preset {a.preset}")

    def progress(g, best):
        if not a.quiet:
            print(f"\rgeneration {g + 1}/{cfg.generations}  best {best * 1e3:.4f} mm",
                  end="", file=sys.stderr, flush=True)
    try:
        opt = search(cfg, progress)
        if not a.quiet:
            print(file=sys.stderr)
        summary = write_groups(opt, cfg, Path(a.out), command)
    except SoftbotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for label, rows in summary.items():
        print(label, " ".join(f"{r['fitness_m'] * 1e3:.3f}" for r in rows), "mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
