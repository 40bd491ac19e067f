"""HyperNEAT substrates: layers of neurons placed at coordinates, and which layers link to which.

A substrate is read from YAML (``configs/substrates/NAME.yaml`` or a path)::

    name: paper
    inputs: [x, y, z, material]        # what each input neuron is fed, in order
    layers:                            # first = inputs, last = outputs, hidden in between
      - {name: input,  neurons: [[-1, -1], [-0.5, -1], [0.5, -1], [1, -1]]}
      - {name: hidden_1, neurons: [[-2, 0], [-1, 0], [0, 0], [1, 0], [2, 0]]}
      - {name: output, neurons: [[0, 3]]}
    links: all_earlier                 # or {hidden_1: [input], output: [input, hidden_1]}

Coordinates are 2-D ``[x, y]`` or 3-D ``[x, y, z]`` (the same for every neuron); the CPPN then
takes 2 * dimension inputs (x1, y1[, z1], x2, y2[, z2]). Links only go from an earlier layer
to a later one, so the network is feed-forward and is evaluated layer by layer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from taichi_softbot.dataconf import from_dict, load_yaml
from taichi_softbot.errors import ConfigError

#: Values a voxel can feed an input neuron; the columns of the decoder's query grid.
INPUT_COLUMNS = {"x": 0, "y": 1, "z": 2, "material": 3}
DEFAULT_SUBSTRATE = "paper"


@dataclass
class Layer:
    """One layer: a name and the coordinates of its neurons."""

    name: str = ""
    neurons: list[list[float]] = field(default_factory=list)


@dataclass
class Substrate:
    """Neuron geometry and layer-to-layer links of a HyperNEAT substrate (validated by check)."""

    name: str = "custom"
    description: str = ""
    inputs: list[str] = field(default_factory=lambda: ["x", "y", "z", "material"])
    layers: list[Layer] = field(default_factory=list)
    links: str | dict[str, list[str]] = "all_earlier"

    # --- validation ---

    def _err(self, msg: str) -> ConfigError:
        return ConfigError(f"substrate '{self.name}': {msg}")

    def check(self) -> None:
        if len(self.layers) < 2:
            raise self._err(f"needs at least 2 layers (inputs and outputs), got {len(self.layers)}")
        names = [layer.name for layer in self.layers]
        for i, layer in enumerate(self.layers):
            if not layer.name:
                raise self._err(f"layer {i} has no name")
            if not layer.neurons:
                raise self._err(f"layer '{layer.name}' has no neurons")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise self._err(f"layer name '{dup[0]}' is used twice")
        dims = {len(c) for layer in self.layers for c in layer.neurons}
        if len(dims) != 1 or dims.pop() not in (2, 3):
            counts = sorted({len(c) for layer in self.layers for c in layer.neurons})
            raise self._err("every neuron needs 2 coordinates [x, y] or 3 [x, y, z], all the "
                            f"same number; got {counts}")
        for layer in self.layers:
            for c in layer.neurons:
                if not all(math.isfinite(v) for v in c):
                    raise self._err(f"layer '{layer.name}': coordinate {c} is not finite")
        seen: dict[tuple, str] = {}
        for layer in self.layers:
            for c in layer.neurons:
                key = tuple(float(v) for v in c)
                if key in seen:
                    raise self._err(f"two neurons at {list(key)} (layers '{seen[key]}' and "
                                    f"'{layer.name}'): a CPPN cannot tell them apart")
                seen[key] = layer.name
        bad = [n for n in self.inputs if n not in INPUT_COLUMNS]
        if bad:
            raise self._err(f"input '{bad[0]}' is not allowed; allowed: {', '.join(INPUT_COLUMNS)}")
        if len(self.inputs) != len(self.layers[0].neurons):
            raise self._err(f"{len(self.inputs)} inputs named but the input layer "
                            f"'{self.layers[0].name}' has {len(self.layers[0].neurons)} neurons")
        self._layer_sources()   # checks the links

    def _layer_sources(self) -> list[list[int]]:
        """For each layer index, the indices of the layers that link into it (validated)."""
        names = [layer.name for layer in self.layers]
        if isinstance(self.links, str):
            if self.links != "all_earlier":
                raise self._err(f"links '{self.links}' is not allowed; allowed: 'all_earlier' or a "
                                f"mapping of layer -> list of earlier layers")
            return [list(range(i)) for i in range(len(self.layers))]
        if not isinstance(self.links, dict):
            raise self._err("links must be 'all_earlier' or a mapping layer -> [layers]")
        sources: list[list[int]] = [[] for _ in self.layers]
        for dst, srcs in self.links.items():
            if dst not in names:
                raise self._err(f"links: unknown layer '{dst}'; layers: {', '.join(names)}")
            d = names.index(dst)
            if d == 0:
                raise self._err(f"links: the input layer '{dst}' cannot receive links")
            if isinstance(srcs, str):
                srcs = [srcs]
            if not isinstance(srcs, (list, tuple)):
                raise self._err(f"links.{dst}: expected a list of layer names, got {srcs!r}")
            for s in srcs:
                if s not in names:
                    raise self._err(f"links.{dst}: unknown layer '{s}'; layers: {', '.join(names)}")
                if names.index(s) >= d:
                    raise self._err(f"links.{dst}: layer '{s}' is not earlier than '{dst}' "
                                    f"(links must be feed-forward)")
                if names.index(s) not in sources[d]:
                    sources[d].append(names.index(s))
        for d in range(1, len(self.layers)):
            if not sources[d]:
                raise self._err(f"layer '{names[d]}' receives no links")
            sources[d].sort()
        return sources

    # --- derived geometry (arrays; the substrate is treated as immutable once checked) ---

    @property
    def dimension(self) -> int:
        return len(self.layers[0].neurons[0])

    @property
    def cppn_inputs(self) -> int:
        """Inputs of the CPPN that paints it: source and target coordinates."""
        return 2 * self.dimension

    @cached_property
    def layer_slices(self) -> list[slice]:
        """Indices of each layer's neurons in the flat neuron order (layer by layer)."""
        out, start = [], 0
        for layer in self.layers:
            out.append(slice(start, start + len(layer.neurons)))
            start += len(layer.neurons)
        return out

    @cached_property
    def coords(self) -> np.ndarray:
        """[N, dimension] coordinates of all neurons, layer by layer."""
        return np.array([c for layer in self.layers for c in layer.neurons], dtype=np.float64)

    @property
    def num_neurons(self) -> int:
        return len(self.coords)

    @property
    def input_indices(self) -> np.ndarray:
        return np.arange(self.layer_slices[0].start, self.layer_slices[0].stop)

    @property
    def output_indices(self) -> np.ndarray:
        s = self.layer_slices[-1]
        return np.arange(s.start, s.stop)

    @property
    def hidden_indices(self) -> np.ndarray:
        return np.arange(self.layer_slices[0].stop, self.layer_slices[-1].start)

    @property
    def num_hidden(self) -> int:
        return len(self.hidden_indices)

    @cached_property
    def sources(self) -> list[np.ndarray]:
        """For each layer, the flat indices of every neuron that links into it (empty for 0)."""
        out = []
        for srcs in self._layer_sources():
            idx = [np.arange(self.layer_slices[s].start, self.layer_slices[s].stop) for s in srcs]
            out.append(np.concatenate(idx) if idx else np.zeros(0, dtype=int))
        return out

    @cached_property
    def link_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(src, dst) flat indices of every potential link, grouped by target layer, then by
        target neuron, then by source neuron."""
        src, dst = [], []
        for li in range(1, len(self.layers)):
            sl = self.layer_slices[li]
            for d in range(sl.start, sl.stop):
                src.append(self.sources[li])
                dst.append(np.full(len(self.sources[li]), d))
        return np.concatenate(src), np.concatenate(dst)

    @property
    def num_links(self) -> int:
        return len(self.link_pairs[0])

    @property
    def input_columns(self) -> np.ndarray:
        """Column of the query grid (x, y, z, material) fed to each input neuron."""
        return np.array([INPUT_COLUMNS[n] for n in self.inputs])

    def describe(self) -> str:
        sizes = " -> ".join(str(len(layer.neurons)) for layer in self.layers)
        return (f"substrate '{self.name}' ({self.dimension}-D): {sizes} neurons, "
                f"{self.num_hidden} hidden, {self.num_links} potential links")


def substrate_dirs() -> list[Path]:
    dirs = []
    try:
        import taichi_softbot_configs
        dirs.append(Path(taichi_softbot_configs.__path__[0]) / "substrates")
    except ImportError:
        pass
    return dirs


def substrate_names() -> list[str]:
    return sorted({p.stem for d in substrate_dirs() if d.is_dir() for p in d.glob("*.yaml")})


def substrate_from_dict(data: dict, name: str = "custom") -> Substrate:
    """A checked Substrate from a YAML mapping (one-line ConfigError on any problem)."""
    if not isinstance(data, dict):
        raise ConfigError(f"substrate '{name}': expected a mapping, got {type(data).__name__}")
    data = dict(data)
    data.setdefault("name", name)
    return from_dict(Substrate, data, prefix="substrate.")


def load_substrate(name_or_path: "str | Path | Substrate | dict" = DEFAULT_SUBSTRATE) -> Substrate:
    """A substrate by name (configs/substrates/NAME.yaml), YAML path, mapping or instance."""
    if isinstance(name_or_path, Substrate):
        name_or_path.check()
        return name_or_path
    if isinstance(name_or_path, dict):
        return substrate_from_dict(name_or_path)
    key = str(name_or_path)
    path = Path(key)
    if not (path.suffix in (".yaml", ".yml") and path.is_file()):
        path = next((d / f"{key}.yaml" for d in substrate_dirs() if (d / f"{key}.yaml").is_file()),
                    None)
    if path is None:
        if key.endswith((".yaml", ".yml")):
            raise ConfigError(f"substrate file '{key}' not found")
        raise ConfigError(f"unknown substrate '{key}'; known: {', '.join(substrate_names())} "
                          f"(or a path to a .yaml file)")
    try:
        return substrate_from_dict(load_yaml(path), name=path.stem)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
