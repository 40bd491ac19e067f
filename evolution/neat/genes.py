"""Node and connection genes of a NEAT genome (plain records, copied on inheritance)."""
from __future__ import annotations


class NodeGene:
    """A hidden or output node: activation(bias + response * aggregation(inputs))."""

    __slots__ = ("key", "activation", "bias", "response", "aggregation")

    def __init__(self, key: int, activation: str, bias: float, response: float,
                 aggregation: str):
        self.key = key
        self.activation = activation
        self.bias = bias
        self.response = response
        self.aggregation = aggregation

    def copy(self) -> "NodeGene":
        return NodeGene(self.key, self.activation, self.bias, self.response, self.aggregation)

    def __getstate__(self):
        return (self.key, self.activation, self.bias, self.response, self.aggregation)

    def __setstate__(self, s):
        self.key, self.activation, self.bias, self.response, self.aggregation = s

    def __eq__(self, other):
        return isinstance(other, NodeGene) and self.__getstate__() == other.__getstate__()

    def __repr__(self):
        return (f"NodeGene({self.key}, {self.activation}, bias={self.bias:.4g}, "
                f"response={self.response:.4g}, {self.aggregation})")


class ConnectionGene:
    """A connection in -> out with its weight, enabled flag and historical marking."""

    __slots__ = ("inp", "out", "weight", "enabled", "innovation")

    def __init__(self, inp: int, out: int, weight: float, enabled: bool, innovation: int):
        self.inp = inp
        self.out = out
        self.weight = weight
        self.enabled = enabled
        self.innovation = innovation

    @property
    def key(self) -> tuple[int, int]:
        return (self.inp, self.out)

    def copy(self) -> "ConnectionGene":
        return ConnectionGene(self.inp, self.out, self.weight, self.enabled, self.innovation)

    def __getstate__(self):
        return (self.inp, self.out, self.weight, self.enabled, self.innovation)

    def __setstate__(self, s):
        self.inp, self.out, self.weight, self.enabled, self.innovation = s

    def __eq__(self, other):
        return isinstance(other, ConnectionGene) and self.__getstate__() == other.__getstate__()

    def __repr__(self):
        return (f"ConnectionGene({self.inp}->{self.out}, w={self.weight:.4g}, "
                f"{'on' if self.enabled else 'off'}, #{self.innovation})")
