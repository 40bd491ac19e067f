"""The `hyperneat` decoder: each genome's expressed substrate queried at every voxel.

The substrate and expression settings belong to the `hyperneat` algorithm (they also size its
CPPN and feed its complexity figures), so this decoder asks the optimiser, which holds an
`expresser`, for the network (`optimizer.network(genome)`, a SubstrateNetwork) and then does
what the `cppn` decoder does: one vectorised query with (x, y, z, material) at all voxels of
all morphologies, output clamped to [-clamp, clamp] (2 pi by default) and used as the phase
offset in cycles. Options: `inputs` ("raw" indices as the paper, or "normalized" to [-1, 1])
and `clamp`, as for `cppn`.
"""
from __future__ import annotations

from taichi_softbot.errors import ConfigError

from ..decoders import CPPNDecoder
from ..registry import DECODERS
from .expression import Expresser


@DECODERS.register("hyperneat")
class HyperNEATDecoder(CPPNDecoder):
    """Phases from the substrate network the optimiser expresses from each CPPN genome."""

    name = "hyperneat"

    def optimizer_kwargs(self) -> dict:
        # the CPPN's inputs (2 x substrate dimension) follow from the algorithm's substrate
        return {"num_outputs": 1}

    def decode(self, genomes, morphologies, optimizer=None):
        if not (isinstance(getattr(optimizer, "expresser", None), Expresser)
                and callable(getattr(optimizer, "network", None))):
            raise ConfigError("decoder 'hyperneat' needs an algorithm that expresses substrates "
                              "(algorithm 'hyperneat'); got "
                              f"{getattr(optimizer, 'name', type(optimizer).__name__)!r}")
        return super().decode(genomes, morphologies, optimizer)
