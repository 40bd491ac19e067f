"""The ask/tell contract every optimiser implements (as in CMA-ES and evosax).

    opt = OPTIMIZERS.get("neat")(config, rng)
    while not done:
        genomes = opt.ask()              # list of genomes (any picklable objects)
        opt.tell(fitnesses)              # one float per genome, higher is better, NaN = failed

Optimisers know nothing of physics: a decoder (named by `decoder`) turns their genomes into
phase arrays. All randomness comes from the `rng` they are given (numpy Generator).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Sequence

import numpy as np


class Optimizer(ABC):
    """Base class of optimisers. Subclasses set `name`, `config_class` and `decoder`."""

    name: str = "optimizer"
    config_class: type | None = None   # dataclass of its settings (section `algorithm` of a run)
    decoder: str = "direct"            # default decoder name in evolution.registry.DECODERS

    def __init__(self, config: Any, rng: np.random.Generator, genome_size: int | None = None):
        self.config = config
        self.rng = rng
        self.genome_size = genome_size  # length of a direct genome (decoders tell), if any
        self.generation = 0

    @abstractmethod
    def ask(self) -> list:
        """The genomes of the current generation, to be evaluated."""

    @abstractmethod
    def tell(self, fitnesses: Sequence[float]) -> None:
        """Fitnesses of the last asked genomes, in order; NaN marks a failed evaluation."""

    @property
    @abstractmethod
    def best(self) -> tuple[Any, float]:
        """(genome, fitness) of the best individual found so far."""

    def stats(self) -> dict:
        """Extra per-generation figures for history.csv (e.g. number of species)."""
        return {}

    def genome_stats(self, genome) -> dict:
        """Size figures of a genome for history.csv: nodes and connections."""
        return {"nodes": 0, "connections": 0}

    def genome_to_dict(self, genome) -> dict:
        """A JSON-safe description of a genome (champion files)."""
        return {"values": np.asarray(genome).tolist()}

    def state_dict(self) -> dict:
        """Everything needed to continue from here (pickled into checkpoints)."""
        return {k: v for k, v in self.__dict__.items() if k not in ("config", "rng")}

    def load_state_dict(self, state: dict) -> None:
        self.__dict__.update(state)


def nan_to_worst(fitnesses: Sequence[float]) -> np.ndarray:
    """Fitness with NaN (failed simulations) replaced by -inf so that they always lose."""
    f = np.asarray(fitnesses, dtype=np.float64)
    return np.where(np.isfinite(f), f, -np.inf)
