"""HyperNEAT as an ask/tell optimiser: NEAT evolves CPPNs, each CPPN paints a fixed substrate.

`HyperNEAT` is NEAT (evolution.neat.optimizer) with two changes: its CPPNs take
2 x substrate dimension inputs (x1, y1, x2, y2 on the paper's 2-D substrate) and one output,
and `network(genome)` returns the expressed substrate (a SubstrateNetwork) instead of the CPPN,
so that the decoders query the substrate at every voxel. Settings: NEAT's, plus the substrate
and the expression options (see evolution.hyperneat.expression and docs/hyperneat.md).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from taichi_softbot.errors import ConfigError

from ..neat.config import NEATConfig
from ..neat.cppn import FeedForwardCPPN
from ..neat.optimizer import NEAT
from ..registry import OPTIMIZERS
from .expression import Expresser, SubstrateNetwork, expression_options
from .substrate import DEFAULT_SUBSTRATE, load_substrate


@dataclass
class HyperNEATConfig(NEATConfig):
    """NEAT's settings (num_inputs/num_outputs are set from the substrate) plus expression."""

    substrate: str = DEFAULT_SUBSTRATE   # configs/substrates name or YAML path
    threshold: float = 0.2               # |w| <= threshold: no link
    weight_range: float = 3.0            # expressed weights in [-weight_range, weight_range]
    activation: str = "relu"             # substrate hidden neurons
    output_activation: str | None = None  # null: identity (quirks none) / activation (authors)
    quirks: Literal["none", "authors"] = "none"

    def check(self) -> None:
        super().check()
        options = expression_options(self)
        options.check()
        try:
            load_substrate(self.substrate)
        except ConfigError as exc:
            raise ConfigError(f"algorithm.substrate: {exc}") from None
        Expresser(options)               # the quirks' wiring is checked now, before any run


@OPTIMIZERS.register("hyperneat")
class HyperNEAT(NEAT):
    """NEAT over CPPNs whose expressed substrates are the controllers."""

    name = "hyperneat"
    config_class = HyperNEATConfig
    decoder = "hyperneat"

    def __init__(self, config: HyperNEATConfig | None, rng: np.random.Generator,
                 num_inputs: int | None = None, num_outputs: int | None = None,
                 activation_options: Sequence[str] | None = None, genome_size=None):
        # num_inputs from a decoder is the voxel query's width (x, y, z, material); the CPPN's
        # own inputs follow from the substrate, so it is not used here.
        config = HyperNEATConfig() if config is None else config
        if not isinstance(config, HyperNEATConfig):
            raise ConfigError(f"hyperneat needs a HyperNEATConfig, got {type(config).__name__}")
        if num_outputs not in (None, 1):
            raise ConfigError(f"hyperneat paints one phase output; got num_outputs={num_outputs}")
        expresser = Expresser(expression_options(config))
        super().__init__(config, rng, num_inputs=expresser.cppn_inputs, num_outputs=1,
                         activation_options=activation_options, genome_size=genome_size)
        self.expresser = expresser

    @property
    def substrate(self):
        """The substrate as expressed (the authors' wiring under quirks 'authors')."""
        return self.expresser.substrate

    def cppn(self, genome) -> FeedForwardCPPN:
        return FeedForwardCPPN.from_genome(genome, self.config)

    def network(self, genome) -> SubstrateNetwork:
        """The substrate network the genome's CPPN expresses (what the decoders query)."""
        return self.expresser.express(self.cppn(genome))

    def genome_stats(self, genome) -> dict:
        """nodes / connections of the expressed substrate (hidden neurons on an input-output
        path, expressed links), and the CPPN's own as cppn_nodes / cppn_connections."""
        cppn = super().genome_stats(genome)
        net = self.network(genome).stats()
        return {"nodes": net["hidden"], "connections": net["connections"],
                "cppn_nodes": cppn["nodes"], "cppn_connections": cppn["connections"],
                "hidden_fed": net["hidden_fed"], "hidden_total": net["hidden_total"],
                "connections_used": net["connections_used"]}

    def genome_to_dict(self, genome) -> dict:
        d = super().genome_to_dict(genome)
        d["substrate"] = self.network(genome).to_dict()
        return d
