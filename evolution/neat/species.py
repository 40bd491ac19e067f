"""Speciation by compatibility distance against the species' representatives.

Each genome joins the closest species whose representative (a member of the previous
generation) lies within `compatibility_threshold`; otherwise it founds a new species and
represents it. After the split each species takes a random member as representative for the
next generation (Stanley & Miikkulainen 2002: "a random member of the species").
"""
from __future__ import annotations

import math

import numpy as np

from .config import NEATConfig
from .genome import Genome, distance

_FITNESS_FUNCS = {
    "max": max,
    "min": min,
    "mean": lambda v: sum(v) / len(v),
    "median": lambda v: float(np.median(v)),
}


class Species:
    """A niche: members of the current generation and its fitness history."""

    def __init__(self, key: int, generation: int, representative: Genome):
        self.key = key
        self.created = generation
        self.last_improved = generation
        self.best_fitness = -math.inf          # best species fitness seen so far
        self.representative = representative
        self.members: list[Genome] = []
        self.fitness: float | None = None      # species_fitness_func of the members

    def __repr__(self):
        return f"Species({self.key}, members={len(self.members)}, fitness={self.fitness})"


def species_fitness(s: Species, cfg: NEATConfig) -> float:
    """`species_fitness_func` of the members' fitness (failed members count as -inf)."""
    vals = [m.fitness for m in s.members]
    if any(v == -math.inf for v in vals) and cfg.species_fitness_func in ("mean", "median"):
        finite = [v for v in vals if v != -math.inf]
        if not finite:
            return -math.inf
        # a mean with -inf would be -inf: rank failed members just below the worst finite one
        low = min(finite) - 1.0
        vals = [v if v != -math.inf else low for v in vals]
    return float(_FITNESS_FUNCS[cfg.species_fitness_func](vals))


def speciate(population: list[Genome], species: dict[int, Species], cfg: NEATConfig,
             rng: np.random.Generator, generation: int, next_key: int
             ) -> tuple[dict[int, Species], int]:
    """Split `population` into species (existing ones kept by key); returns (species, next_key)."""
    thr = cfg.compatibility_threshold
    reps: list[tuple[int, Genome]] = [(k, species[k].representative) for k in sorted(species)]
    members: dict[int, list[Genome]] = {k: [] for k, _ in reps}
    founders: dict[int, Genome] = {}
    for g in population:
        best_k, best_d = None, thr
        for k, rep in reps:
            d = distance(rep, g, cfg)
            if d < best_d:
                best_k, best_d = k, d
        if best_k is None:
            best_k = next_key
            next_key += 1
            reps.append((best_k, g))
            members[best_k] = []
            founders[best_k] = g
        members[best_k].append(g)
    out: dict[int, Species] = {}
    for k, ms in members.items():
        if not ms:
            continue  # no member left: the species is extinct
        s = species.get(k) or Species(k, generation, founders[k])
        s.members = ms
        s.representative = ms[int(rng.integers(len(ms)))]
        out[k] = s
    return out, next_key
