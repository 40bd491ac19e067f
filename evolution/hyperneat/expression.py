"""Expression: a CPPN paints the weights and biases of a substrate, giving a network to query.

For every potential link src -> dst the CPPN is queried at (coords(src), coords(dst)); for every
non-input neuron at its bias query. All queries go in ONE vectorised CPPN call. Weights with
|w| <= threshold are pruned (no link); the others are scaled into [-weight_range, weight_range].

Two modes (docs/hyperneat.md sets them side by side), R = weight_range, t = threshold:

- ``quirks: none`` (default, what the paper describes):
  weight w' = sign(w) * R * (min(|w|, 1) - t) / (1 - t), continuous from 0 at the threshold
  to +-R at |w| >= 1; bias b' = R * clip(b, -1, 1), queried at (x, y, 0, 0); hidden neurons use
  `activation` (ReLU), the output neuron `output_activation` (identity), so offsets can be < 0.
- ``quirks: authors`` (the authors' client/hyperneat code, bit for bit in its arithmetic):
  the last input neuron is dropped and the one before it is fed the last input, i.e. on the
  paper substrate the neuron at (0.5, -1) sees the material and z is never seen; weight
  w' = +-R if |w| > 1 else R * w; bias (queried at (x, x, 0, 0)) b' = +-R if |b| > R else R * b
  (so biases reach +-3R for |b| <= R); every neuron, the output included, is ReLU, so every
  offset is >= 0.

A NaN weight from the CPPN is pruned; a NaN bias propagates (the controller then fails).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from taichi_softbot.errors import ConfigError, SoftbotError

from ..registry import ACTIVATIONS
from .substrate import DEFAULT_SUBSTRATE, Layer, Substrate, load_substrate


@dataclass
class ExpressionOptions:
    """How a CPPN is turned into a substrate network (part of the hyperneat algorithm config)."""

    substrate: str = DEFAULT_SUBSTRATE   # name in configs/substrates or a path to a YAML file
    threshold: float = 0.2               # |CPPN output| <= threshold: no link
    weight_range: float = 3.0            # expressed weights lie in [-weight_range, weight_range]
    activation: str = "relu"             # of the hidden neurons (evolution.registry.ACTIVATIONS)
    output_activation: str | None = None  # null: identity (quirks none) / `activation` (authors)
    quirks: Literal["none", "authors"] = "none"

    def check(self) -> None:
        if not (0.0 <= self.threshold < 1.0):
            raise ConfigError(f"algorithm.threshold must be in [0, 1), got {self.threshold}")
        if not (self.weight_range > 0 and math.isfinite(self.weight_range)):
            raise ConfigError(f"algorithm.weight_range must be a positive number, "
                              f"got {self.weight_range}")
        for key in ("activation", "output_activation"):
            name = getattr(self, key)
            if name is not None and name not in ACTIVATIONS:
                raise ConfigError(f"algorithm.{key}: unknown activation function '{name}'; "
                                  f"known: {', '.join(ACTIVATIONS.names())}")

    @property
    def output_activation_name(self) -> str:
        if self.output_activation is not None:
            return self.output_activation
        return self.activation if self.quirks == "authors" else "identity"


def expression_options(obj) -> ExpressionOptions:
    """The ExpressionOptions fields of any config object that has them (HyperNEATConfig)."""
    if isinstance(obj, ExpressionOptions):
        return obj
    names = [f.name for f in dataclasses.fields(ExpressionOptions)]
    return ExpressionOptions(**{n: getattr(obj, n) for n in names})


def authors_wiring(substrate: Substrate) -> Substrate:
    """The substrate as the authors' code built it: the input list held the second-to-last input
    neuron twice and never the last one, so the last input value overwrote the one before it
    (paper: neuron (0.5, -1) gets the material, z is lost, neuron (1, -1) does not exist)."""
    if substrate.dimension != 2:
        raise ConfigError(f"quirks 'authors' reproduces the authors' 2-D substrate code; "
                          f"substrate '{substrate.name}' is {substrate.dimension}-D")
    if len(substrate.inputs) < 2:
        raise ConfigError(f"quirks 'authors' needs at least 2 inputs; substrate "
                          f"'{substrate.name}' has {len(substrate.inputs)}")
    first = substrate.layers[0]
    layers = [Layer(first.name, [list(c) for c in first.neurons[:-1]])] + [
        Layer(layer.name, [list(c) for c in layer.neurons]) for layer in substrate.layers[1:]]
    out = dataclasses.replace(substrate, name=f"{substrate.name}[authors]", layers=layers,
                              inputs=list(substrate.inputs[:-2]) + [substrate.inputs[-1]])
    out.check()
    return out


def scale_weights(w: np.ndarray, threshold: float, weight_range: float,
                  quirks: str = "none") -> tuple[np.ndarray, np.ndarray]:
    """(expressed weights, mask of expressed links) from raw CPPN outputs (NaN: pruned)."""
    w = np.asarray(w, dtype=np.float64)
    a = np.abs(w)
    keep = a > threshold                      # False for NaN
    if quirks == "authors":
        scaled = np.where(a > 1.0, np.sign(w) * weight_range, w * weight_range)
    else:
        scaled = np.sign(w) * weight_range * (np.minimum(a, 1.0) - threshold) / (1.0 - threshold)
    return np.where(keep, scaled, 0.0), keep


def scale_biases(b: np.ndarray, weight_range: float, quirks: str = "none") -> np.ndarray:
    """Expressed biases from raw CPPN outputs (never pruned)."""
    b = np.asarray(b, dtype=np.float64)
    if quirks == "authors":
        return np.where(b > weight_range, weight_range,
                        np.where(b < -weight_range, -weight_range, b * weight_range))
    return weight_range * np.clip(b, -1.0, 1.0)


def query_points(substrate: Substrate, quirks: str = "none") -> tuple[np.ndarray, np.ndarray]:
    """(link queries [L, 2d], bias queries [B, 2d]) in link_pairs / non-input neuron order."""
    c = substrate.coords
    src, dst = substrate.link_pairs
    links = np.hstack([c[src], c[dst]])
    tgt = c[substrate.layer_slices[0].stop:]
    if quirks == "authors":            # (x, x, 0, 0): x given where y belongs
        first = np.column_stack([tgt[:, 0], tgt[:, 0]])
    else:
        first = tgt
    biases = np.hstack([first, np.zeros_like(tgt)])
    return links, biases


def _as_function(cppn) -> Callable[[np.ndarray], np.ndarray]:
    fn = getattr(cppn, "activate", cppn)
    if not callable(fn):
        raise TypeError(f"a CPPN must be callable or have activate(X), got {type(cppn).__name__}")
    return fn


class SubstrateNetwork:
    """The expressed substrate: dense weight blocks per layer, biases, and activations.

    `activate(X[V, 4])` takes the decoder's query grid (x, y, z, material per voxel) and
    returns the output neurons' values [V, n_out], for all voxels at once (one matrix product
    per layer).
    """

    def __init__(self, substrate: Substrate, weights: np.ndarray, mask: np.ndarray,
                 biases: np.ndarray, activation: str, output_activation: str):
        self.substrate = substrate
        n = substrate.num_neurons
        src, dst = substrate.link_pairs
        self.W = np.zeros((n, n))             # W[src, dst]; 0 where no link
        self.W[src, dst] = weights
        self.E = np.zeros((n, n), dtype=bool)  # expressed links
        self.E[src, dst] = mask
        self.bias = np.zeros(n)
        self.bias[substrate.layer_slices[0].stop:] = biases
        self.activation_names = (activation, output_activation)
        self._act = ACTIVATIONS.get(activation)
        self._out_act = ACTIVATIONS.get(output_activation)

    def activate(self, X: np.ndarray) -> np.ndarray:
        """Output values [V, n_out] for the query rows X[V, 4] = (x, y, z, material)."""
        s = self.substrate
        X = np.asarray(X, dtype=np.float64)
        A = np.zeros((X.shape[0], s.num_neurons))
        A[:, s.layer_slices[0]] = X[:, s.input_columns]
        last = len(s.layers) - 1
        for li in range(1, len(s.layers)):
            sl, srcs = s.layer_slices[li], s.sources[li]
            pre = A[:, srcs] @ self.W[np.ix_(srcs, np.arange(sl.start, sl.stop))] + self.bias[sl]
            A[:, sl] = (self._out_act if li == last else self._act)(pre)
        return A[:, s.layer_slices[-1]].copy()

    __call__ = activate

    def stats(self) -> dict:
        """Size of the expressed network (the complexity metric):

        - connections: expressed links (|w| > threshold);
        - hidden: hidden neurons on an expressed path from an input to an output (they carry
          the voxel's inputs to the offset), with hidden_fed (>= 1 incoming link) and
          hidden_total (the substrate's hidden neurons, always expressed, 13 on the paper's);
        - connections_used: expressed links on an input-to-output path.
        """
        s, E = self.substrate, self.E
        n = s.num_neurons
        fwd = np.zeros(n, dtype=bool)
        fwd[s.layer_slices[0]] = True
        for li in range(1, len(s.layers)):    # layers are in topological order
            sl = s.layer_slices[li]
            fwd[sl] = (E[fwd][:, sl]).any(axis=0)
        bwd = np.zeros(n, dtype=bool)
        bwd[s.layer_slices[-1]] = True
        for li in range(len(s.layers) - 2, -1, -1):
            sl = s.layer_slices[li]
            bwd[sl] = (E[sl][:, bwd]).any(axis=1)
        hid = s.hidden_indices
        on_path = fwd & bwd
        used = E & fwd[:, None] & bwd[None, :]
        return {"connections": int(E.sum()), "hidden": int(on_path[hid].sum()),
                "hidden_fed": int(E[:, hid].any(axis=0).sum()), "hidden_total": int(len(hid)),
                "connections_used": int(used.sum())}

    def to_dict(self) -> dict:
        """JSON-safe description: neurons and expressed links with their weights."""
        s = self.substrate
        src, dst = np.nonzero(self.E)
        return {"substrate": s.name, "coords": s.coords.tolist(), "inputs": list(s.inputs),
                "layers": [layer.name for layer in s.layers],
                "bias": self.bias.tolist(), "activation": self.activation_names[0],
                "output_activation": self.activation_names[1],
                "links": [[int(a), int(b), float(self.W[a, b])] for a, b in zip(src, dst)]}


class Expresser:
    """Expression settings bound to a loaded substrate; `express(cppn)` gives a network."""

    def __init__(self, options: ExpressionOptions | None = None):
        self.options = options or ExpressionOptions()
        base = load_substrate(self.options.substrate)
        self.base_substrate = base
        self.substrate = authors_wiring(base) if self.options.quirks == "authors" else base
        self.link_queries, self.bias_queries = query_points(self.substrate, self.options.quirks)
        self.queries = np.vstack([self.link_queries, self.bias_queries])
        for name in (self.options.activation, self.options.output_activation_name):
            try:
                ACTIVATIONS.get(name)
            except SoftbotError as exc:
                raise ConfigError(f"hyperneat: {exc}") from None

    @property
    def cppn_inputs(self) -> int:
        return self.base_substrate.cppn_inputs

    def raw(self, cppn) -> tuple[np.ndarray, np.ndarray]:
        """Raw CPPN outputs (link weights [L], biases [B]) from one vectorised call."""
        out = np.asarray(_as_function(cppn)(self.queries), dtype=np.float64)
        out = out.reshape(len(self.queries), -1)[:, 0]
        n = len(self.link_queries)
        return out[:n], out[n:]

    def express(self, cppn) -> SubstrateNetwork:
        o = self.options
        with np.errstate(all="ignore"):
            w_raw, b_raw = self.raw(cppn)
            w, keep = scale_weights(w_raw, o.threshold, o.weight_range, o.quirks)
            b = scale_biases(b_raw, o.weight_range, o.quirks)
        return SubstrateNetwork(self.substrate, w, keep, b, o.activation, o.output_activation_name)
