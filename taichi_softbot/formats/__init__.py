"""Morphology file formats: the authors' layer JSON, our native format, and Voxelyze VXA."""
from __future__ import annotations

from pathlib import Path

from ..errors import MorphologyError
from ..morphology import Morphology


def read_morphology(path) -> Morphology:
    """Read a morphology file, the format chosen by its content and suffix."""
    path = Path(path)
    if not path.is_file():
        raise MorphologyError(f"{path}: no such morphology file")
    suffix = path.suffix.lower()
    if suffix in (".vxa", ".vxc", ".xml"):
        from . import vxa
        return vxa.read(path)
    if suffix == ".json":
        from . import native
        if native.is_native(path):
            return native.read(path)
        from . import layers_json
        return layers_json.read(path)
    raise MorphologyError(f"{path}: unknown morphology format '{suffix}' "
                          f"(expected .json or .vxa)")
