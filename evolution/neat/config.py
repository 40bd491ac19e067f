"""NEAT settings: one flat dataclass whose keys are neat-python's names (plus a few of ours).

The keys are flat (``algorithm.node_add_prob=0.3`` works as an override); `SECTIONS` says which
neat-python INI section each key belongs to. Defaults are the seed paper's CPPN-NEAT values
(paper-notes: pop_size 50, compatibility_threshold 3.0, ...); unset neat-python keys take
neat-python's example values. Load with ``taichi_softbot.dataconf.from_dict(NEATConfig, d)``
(unknown keys and wrong types are refused) or from an INI file with `evolution.neat.ini`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

from taichi_softbot.errors import ConfigError

from ..activations import FD

INITIAL_CONNECTIONS = ("unconnected", "fs_neat_nohidden", "fs_neat", "fs_neat_hidden",
                       "full_nodirect", "full", "full_direct",
                       "partial_nodirect", "partial", "partial_direct")
AGGREGATION_NAMES = ("sum", "product", "max", "min", "mean", "median", "maxabs")


@dataclass
class NEATConfig:
    """All NEAT settings (flat; see `SECTIONS` for the neat-python section of each key)."""

    # [NEAT]
    pop_size: int = 50
    fitness_criterion: Literal["max", "min", "mean"] = "max"
    fitness_threshold: float = math.inf
    reset_on_extinction: bool = False
    no_fitness_termination: bool = True

    # [DefaultGenome]: network shape
    num_inputs: int = 4
    num_outputs: int = 1
    num_hidden: int = 0
    initial_connection: str = "full"
    feed_forward: bool = True
    # node activation
    activation_default: str = "random"
    activation_mutate_rate: float = 0.4
    activation_options: list[str] = field(default_factory=lambda: list(FD))
    # node aggregation
    aggregation_default: str = "sum"
    aggregation_mutate_rate: float = 0.0
    aggregation_options: list[str] = field(default_factory=lambda: ["sum"])
    # node bias
    bias_init_mean: float = 0.0
    bias_init_stdev: float = 1.0
    bias_init_type: Literal["gaussian", "normal", "uniform"] = "gaussian"
    bias_max_value: float = 30.0
    bias_min_value: float = -30.0
    bias_mutate_power: float = 0.5
    bias_mutate_rate: float = 0.3
    bias_replace_rate: float = 0.3
    # node response (fixed at 1 in the paper)
    response_init_mean: float = 1.0
    response_init_stdev: float = 0.0
    response_init_type: Literal["gaussian", "normal", "uniform"] = "gaussian"
    response_max_value: float = 30.0
    response_min_value: float = -30.0
    response_mutate_power: float = 0.0
    response_mutate_rate: float = 0.0
    response_replace_rate: float = 0.0
    # connection weight
    weight_init_mean: float = 0.0
    weight_init_stdev: float = 1.0
    weight_init_type: Literal["gaussian", "normal", "uniform"] = "gaussian"
    weight_max_value: float = 30.0
    weight_min_value: float = -30.0
    weight_mutate_power: float = 0.5
    weight_mutate_rate: float = 0.8
    weight_replace_rate: float = 0.1
    # connection enabled flag (neat-python semantics: with the rate, redraw True/False 50/50)
    enabled_default: bool = True
    enabled_mutate_rate: float = 0.5
    enabled_rate_to_true_add: float = 0.0
    enabled_rate_to_false_add: float = 0.0
    # structural mutation
    conn_add_prob: float = 0.2
    conn_delete_prob: float = 0.1
    node_add_prob: float = 0.2
    node_delete_prob: float = 0.1
    single_structural_mutation: bool = False
    structural_mutation_surer: Literal["default", "true", "false"] = "default"
    # compatibility
    compatibility_disjoint_coefficient: float = 1.0
    compatibility_weight_coefficient: float = 0.5

    # [DefaultSpeciesSet]
    compatibility_threshold: float = 3.0

    # [DefaultStagnation]
    species_fitness_func: Literal["max", "min", "mean", "median"] = "max"
    max_stagnation: int = 25
    species_elitism: int = 2

    # [DefaultReproduction]
    elitism: int = 1
    survival_threshold: float = 0.2
    min_species_size: int = 1

    # ours (no neat-python equivalent)
    #: "neat-python": node + connection distance keyed by gene key (what the paper's code used);
    #: "stanley": c1*E/N + c2*D/N + c3*W over connection genes aligned by innovation number.
    compatibility_formula: Literal["neat-python", "stanley"] = "neat-python"
    #: Stanley's c1 (excess genes); None = compatibility_disjoint_coefficient.
    compatibility_excess_coefficient: float | None = None
    #: Stanley's N is 1 when the larger genome has fewer genes than this (0: always normalise).
    compatibility_small_genome: int = 20
    #: A gene disabled in either parent is disabled in the child with this probability.
    crossover_disable_prob: float = 0.75

    def check(self) -> None:
        """Refuse values out of range with a one-line ConfigError naming the key."""
        err = ConfigError
        if self.pop_size < 1:
            raise err(f"pop_size must be >= 1, got {self.pop_size}")
        if self.num_inputs < 1 or self.num_outputs < 1:
            raise err("num_inputs and num_outputs must be >= 1")
        if self.num_hidden < 0:
            raise err(f"num_hidden must be >= 0, got {self.num_hidden}")
        if not self.feed_forward:
            raise err("feed_forward: only feed-forward networks are supported (set it true)")
        base = self.initial_connection.split()[0] if self.initial_connection.split() else ""
        if base not in INITIAL_CONNECTIONS:
            raise err(f"initial_connection: {self.initial_connection!r} is not allowed; allowed: "
                      f"{', '.join(INITIAL_CONNECTIONS)}")
        if base.startswith("partial"):
            frac = self.connection_fraction
            if frac is None or not 0.0 <= frac <= 1.0:
                raise err(f"initial_connection: {self.initial_connection!r} needs a fraction "
                          "in [0, 1], e.g. 'partial_direct 0.5'")
        elif len(self.initial_connection.split()) != 1:
            raise err(f"initial_connection: {self.initial_connection!r} takes no fraction")
        for name in [f.name for f in dataclasses.fields(self)]:
            v = getattr(self, name)
            if name.endswith(("_rate", "_prob", "_add")) or name == "survival_threshold":
                if not 0.0 <= v <= 1.0:
                    raise err(f"{name} must be in [0, 1], got {v}")
            if name.endswith(("_mutate_power", "_init_stdev")) and v < 0.0:
                raise err(f"{name} must be >= 0, got {v}")
            if name.endswith("_coefficient") and v is not None and v < 0.0:
                raise err(f"{name} must be >= 0, got {v}")
        for attr in ("bias", "response", "weight"):
            lo, hi = getattr(self, f"{attr}_min_value"), getattr(self, f"{attr}_max_value")
            if not lo <= hi:
                raise err(f"{attr}_min_value ({lo}) must not exceed {attr}_max_value ({hi})")
        if not self.compatibility_threshold > 0.0:
            raise err(f"compatibility_threshold must be > 0, got {self.compatibility_threshold}")
        if self.max_stagnation < 1:
            raise err(f"max_stagnation must be >= 1, got {self.max_stagnation}")
        for name in ("species_elitism", "elitism", "compatibility_small_genome"):
            if getattr(self, name) < 0:
                raise err(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.min_species_size < 1:
            raise err(f"min_species_size must be >= 1, got {self.min_species_size}")
        if not self.activation_options:
            raise err("activation_options must name at least one function")
        from ..registry import ACTIVATIONS
        for name in self.activation_options:
            if name not in ACTIVATIONS:
                raise err(f"activation_options: unknown activation function '{name}'; "
                          f"known: {', '.join(ACTIVATIONS.names())}")
        if self.activation_default not in ("random", "none") and \
                self.activation_default not in ACTIVATIONS:
            raise err(f"activation_default: unknown activation function "
                      f"'{self.activation_default}'")
        if not self.aggregation_options:
            raise err("aggregation_options must name at least one function")
        for name in list(self.aggregation_options) + [self.aggregation_default]:
            if name in ("random", "none") and name == self.aggregation_default:
                continue
            if name not in AGGREGATION_NAMES:
                raise err(f"aggregation '{name}' is unknown; known: {', '.join(AGGREGATION_NAMES)}")

    @property
    def connection_fraction(self) -> float | None:
        """The fraction of a 'partial...' initial_connection, else None."""
        parts = self.initial_connection.split()
        if len(parts) == 2:
            try:
                return float(parts[1])
            except ValueError:
                return None
        return None

    @property
    def surer(self) -> bool:
        """Whether a failed structural mutation falls back to a simpler one (neat-python)."""
        if self.structural_mutation_surer == "default":
            return self.single_structural_mutation
        return self.structural_mutation_surer == "true"


#: neat-python INI section of every key (ours are accepted in [NEAT] or [DefaultGenome]).
SECTIONS: dict[str, str] = {}
for _f in dataclasses.fields(NEATConfig):
    _n = _f.name
    if _n in ("pop_size", "fitness_criterion", "fitness_threshold", "reset_on_extinction",
              "no_fitness_termination"):
        SECTIONS[_n] = "NEAT"
    elif _n == "compatibility_threshold":
        SECTIONS[_n] = "DefaultSpeciesSet"
    elif _n in ("species_fitness_func", "max_stagnation", "species_elitism"):
        SECTIONS[_n] = "DefaultStagnation"
    elif _n in ("elitism", "survival_threshold", "min_species_size"):
        SECTIONS[_n] = "DefaultReproduction"
    else:
        SECTIONS[_n] = "DefaultGenome"
del _f, _n
