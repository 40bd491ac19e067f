"""The table of voxel materials: id -> name, whether it is actuated, and optional overrides.

Ids follow the authors' files: 0 empty, 1 passive, 3 active (contractile). Researchers add
materials with `register_material`; a preset's physical values apply where a material leaves
them as None.
"""
from __future__ import annotations

from dataclasses import dataclass

from .errors import MorphologyError


@dataclass(frozen=True)
class Material:
    id: int
    name: str
    actuated: bool = False           # swells and shrinks with the drive signal
    color: str = "#999999"           # for pictures and VXA palettes
    youngs_modulus: float | None = None  # Pa; None: the preset's value
    density: float | None = None     # kg/m^3; None: the preset's value
    poisson_ratio: float | None = None


EMPTY = 0
PASSIVE = 1
ACTIVE = 3

MATERIALS: dict[int, Material] = {
    EMPTY: Material(EMPTY, "empty", color="#ffffff"),
    PASSIVE: Material(PASSIVE, "passive", color="#3b75af"),
    ACTIVE: Material(ACTIVE, "active", actuated=True, color="#ef8636"),
}


def register_material(material: Material, overwrite: bool = False) -> Material:
    """Add a material id to the table (ids are 0..255, stored as uint8 in morphologies)."""
    if not 0 <= material.id <= 255:
        raise MorphologyError(f"material id {material.id} is outside 0..255")
    if material.id in MATERIALS and not overwrite:
        raise MorphologyError(f"material id {material.id} is already '{MATERIALS[material.id].name}'")
    MATERIALS[material.id] = material
    return material


def material(mid: int) -> Material:
    try:
        return MATERIALS[int(mid)]
    except KeyError:
        raise MorphologyError(f"unknown material id {mid}; known: {sorted(MATERIALS)}") from None


def actuated_ids() -> list[int]:
    return sorted(m.id for m in MATERIALS.values() if m.actuated)
