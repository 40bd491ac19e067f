"""Stagnation, explicit fitness sharing and offspring: the next generation of exactly pop_size.

Fitness sharing (Stanley & Miikkulainen 2002, eq. 2): a member's adjusted fitness is its
fitness divided by its species' size, so a species' share of the next generation is the sum of
its members' adjusted fitness, i.e. its mean fitness. Fitness is shifted by the population's
minimum first so that negative fitness works (the dz metric is signed); failed genomes count 0.
"""
from __future__ import annotations

import math

import numpy as np

from .config import NEATConfig
from .genome import Genome, crossover, fitter_first, mutate
from .innovation import InnovationTracker
from .species import Species, species_fitness


def update_stagnation(species: dict[int, Species], cfg: NEATConfig, generation: int
                      ) -> tuple[list[Species], list[Species]]:
    """(surviving, stagnant) species; the `species_elitism` fittest are never stagnant."""
    for k in sorted(species):
        s = species[k]
        s.fitness = species_fitness(s, cfg)
        if s.fitness > s.best_fitness:
            s.best_fitness = s.fitness
            s.last_improved = generation
    ranked = sorted(species.values(), key=lambda s: (s.fitness, -s.key))  # ascending fitness
    n = len(ranked)
    alive, dead = [], []
    for idx, s in enumerate(ranked):
        stagnant = generation - s.last_improved >= cfg.max_stagnation
        if n - idx <= cfg.species_elitism:   # among the best species_elitism: protected
            stagnant = False
        (dead if stagnant else alive).append(s)
    return alive, dead


def allot_offspring(shares: list[float], pop_size: int, min_size: int) -> list[int]:
    """Integer offspring counts proportional to `shares`, each >= min_size, summing to pop_size.

    Needs len(shares) * min_size <= pop_size. Rounded quotas are corrected one at a time
    toward the quota with the largest rounding error (ties: earlier species).
    """
    n = len(shares)
    total = sum(shares)
    quota = [pop_size * a / total for a in shares] if total > 0.0 else [pop_size / n] * n
    counts = [max(min_size, int(round(q))) for q in quota]
    diff = pop_size - sum(counts)
    while diff != 0:
        if diff > 0:
            j = max(range(n), key=lambda i: (quota[i] - counts[i], -i))
            counts[j] += 1
            diff -= 1
        else:
            able = [i for i in range(n) if counts[i] > min_size]
            j = max(able, key=lambda i: (counts[i] - quota[i], -i))
            counts[j] -= 1
            diff += 1
    return counts


def reproduce(species: dict[int, Species], cfg: NEATConfig, rng: np.random.Generator,
              tracker: InnovationTracker, generation: int, next_key: int
              ) -> tuple[list[Genome] | None, dict[int, Species], int, dict]:
    """Next generation from the evaluated, speciated one.

    Returns (genomes or None when every species stagnated and reset_on_extinction asks for a
    fresh population, surviving species, next genome key, info for stats()).
    """
    pop_size = cfg.pop_size
    tracker.new_generation()
    alive, dead = update_stagnation(species, cfg, generation)
    info = {"stagnant": len(dead)}
    if not alive:
        if cfg.reset_on_extinction:
            return None, {}, next_key, info
        alive = [max(dead, key=lambda s: (s.fitness, -s.key))]  # keep the best species
    alive.sort(key=lambda s: s.key)
    min_size = min(max(cfg.min_species_size, cfg.elitism, 1), pop_size)
    # too many species for pop_size: the least fit ones get no offspring
    while len(alive) * min_size > pop_size:
        alive.remove(min(alive, key=lambda s: (s.fitness, -s.key)))
    finite = [m.fitness for s in alive for m in s.members if m.fitness != -math.inf]
    fmin = min(finite) if finite else 0.0

    def shifted(m: Genome) -> float:
        return m.fitness - fmin if m.fitness != -math.inf else 0.0

    shares = [sum(shifted(m) for m in s.members) / len(s.members) for s in alive]
    counts = allot_offspring(shares, pop_size, min_size)

    new_pop: list[Genome] = []
    for s, spawn in zip(alive, counts):
        ranked = sorted(s.members, key=lambda m: (-m.fitness, m.key))
        n_elite = min(cfg.elitism, spawn, len(ranked))
        new_pop.extend(ranked[:n_elite])          # elites pass unchanged
        cutoff = max(int(math.ceil(cfg.survival_threshold * len(ranked))), 2)
        parents = ranked[:cutoff]
        for _ in range(spawn - n_elite):
            a = parents[int(rng.integers(len(parents)))]
            b = parents[int(rng.integers(len(parents)))]
            if a is b:
                child = a.copy(next_key)
            else:
                p1, p2 = fitter_first(a, b, rng)
                child = crossover(p1, p2, next_key, cfg, rng)
            next_key += 1
            mutate(child, cfg, rng, tracker)
            new_pop.append(child)
    kept = {s.key: s for s in alive}
    return new_pop, kept, next_key, info
