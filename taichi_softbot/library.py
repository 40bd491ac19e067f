"""Named morphology sets shipped with the package (``authors``; ``nf``/``nw`` under configs/sams).

A set is a folder of morphology files; `load_set("authors")` returns its morphologies in file
order. `load_morphology` takes a set member ("authors/catheter_2" or "catheter_2") or a path.
"""
from __future__ import annotations

from importlib.metadata import entry_points
from pathlib import Path

from .errors import MorphologyError
from .formats import read_morphology
from .morphology import Morphology

PACKAGE_SAMS = Path(__file__).parent / "sams"


def _set_dirs() -> dict[str, Path]:
    """Set name -> folder, from the package, the configs package and entry points."""
    dirs: dict[str, Path] = {}
    roots = [PACKAGE_SAMS]
    try:
        import taichi_softbot_configs
        roots.append(Path(taichi_softbot_configs.__path__[0]) / "sams")
    except ImportError:
        pass
    for root in roots:
        if root.is_dir():
            for d in sorted(root.iterdir()):
                if d.is_dir() and any(_files(d)):
                    dirs.setdefault(d.name, d)
    for ep in entry_points(group="taichi_softbot.sams"):
        dirs.setdefault(ep.name, Path(ep.load()))
    return dirs


def _files(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.suffix.lower() in (".json", ".vxa")
                  and not p.name.startswith("_"))


def set_names() -> list[str]:
    return sorted(_set_dirs())


def load_set(name: str) -> list[Morphology]:
    """The morphologies of a named set, or of a folder, or one file as a set of one."""
    dirs = _set_dirs()
    if name in dirs:
        return [read_morphology(p) for p in _files(dirs[name])]
    p = Path(name)
    if p.is_dir():
        files = _files(p)
        if not files:
            raise MorphologyError(f"{p}: folder holds no morphology file (.json, .vxa)")
        return [read_morphology(f) for f in files]
    if p.is_file():
        return [read_morphology(p)]
    raise MorphologyError(f"unknown morphology set '{name}'; known: {', '.join(set_names())}")


def set_members(name: str) -> list[str]:
    """Member names (file stems) of a named set, in file order."""
    dirs = _set_dirs()
    if name not in dirs:
        raise MorphologyError(f"unknown morphology set '{name}'; known: {', '.join(set_names())}")
    return [f.stem for f in _files(dirs[name])]


def load_morphology(name: str) -> Morphology:
    """A morphology by path, by 'set/member' or by a member name unique across sets."""
    p = Path(name)
    if p.is_file():
        return read_morphology(p)
    dirs = _set_dirs()
    if "/" in name and name.split("/", 1)[0] in dirs:
        set_name, member = name.split("/", 1)
        cands = [f for f in _files(dirs[set_name]) if f.stem == member]
        if not cands:
            raise MorphologyError(f"set '{set_name}' has no member '{member}'; members: "
                                  f"{', '.join(set_members(set_name))}")
    else:
        cands = [f for d in dirs.values() for f in _files(d) if f.stem == name]
    if len(cands) == 1:
        return read_morphology(cands[0])
    if len(cands) > 1:
        raise MorphologyError(f"morphology name '{name}' is ambiguous; use SET/{name}")
    raise MorphologyError(f"no morphology file or set member named '{name}' "
                          f"(known sets: {', '.join(set_names())})")
