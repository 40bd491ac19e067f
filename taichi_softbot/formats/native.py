"""Our native morphology format: self-describing JSON with shape, materials and fixed region.

    {"format": "taichi-softbot/morphology", "version": 1, "name": "...", "shape": [nx, ny, nz],
     "layers": [nz strings of nx*ny material digits, index x + nx*y],
     "fixed": [nz strings of 0/1] (optional; default the x=0 slab),
     "phases": [[...]] (optional, cycles, nested [x][y][z]), "meta": {...}}
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import MorphologyError
from ..morphology import Morphology
from . import layers_json

FORMAT = "taichi-softbot/morphology"
VERSION = 1


def is_native(path) -> bool:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("format") == FORMAT


def read(path) -> Morphology:
    m, _ = read_with_phases(path)
    return m


def read_with_phases(path) -> tuple[Morphology, np.ndarray | None]:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise MorphologyError(f"{path}: cannot read native morphology: {exc}") from None
    if data.get("version") != VERSION:
        raise MorphologyError(f"{path}: unsupported version {data.get('version')!r} "
                              f"(this reader knows {VERSION})")
    try:
        shape = tuple(int(v) for v in data["shape"])
        layers = data["layers"]
    except (KeyError, TypeError, ValueError) as exc:
        raise MorphologyError(f"{path}: missing or bad key {exc}") from None
    if len(shape) != 3 or min(shape) < 1:
        raise MorphologyError(f"{path}: shape must be three positive integers, got {shape}")
    m = layers_json.from_layers(layers, shape=shape, name=str(data.get("name", path.stem)),
                                source=str(path))
    if "fixed" in data:
        fixed = layers_json.from_layers(data["fixed"], shape=shape, source=str(path) + " (fixed)",
                                        validate=False).materials
        if not set(np.unique(fixed).tolist()) <= {0, 1}:
            raise MorphologyError(f"{path}: fixed layers must hold only 0 and 1")
        m = m.copy(fixed_region=fixed.astype(bool))
    m.meta = dict(data.get("meta", {}))
    m.validate()
    phases = None
    if data.get("phases") is not None:
        phases = np.asarray(data["phases"], dtype=np.float64)
        if phases.shape != shape:
            raise MorphologyError(f"{path}: phases have shape {phases.shape}, expected {shape}")
    return m, phases


def write(m: Morphology, path, phases: np.ndarray | None = None) -> None:
    data = {"format": FORMAT, "version": VERSION, "name": m.name, "shape": list(m.shape),
            "layers": layers_json.to_layers(m),
            "fixed": layers_json.to_layers(Morphology(m.fixed_region.astype(np.uint8),
                                                      fixed_region=m.fixed_region)),
            "meta": m.meta}
    if phases is not None:
        data["phases"] = np.asarray(phases, dtype=float).tolist()
    Path(path).write_text(json.dumps(data) + "\n")
