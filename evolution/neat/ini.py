"""Read a neat-python INI configuration file into a NEATConfig.

Sections [NEAT], [DefaultGenome], [DefaultSpeciesSet], [DefaultStagnation] and
[DefaultReproduction] are read; a key in the wrong section or unknown to both neat-python and
NEATConfig is refused with a one-line ConfigError naming it. Keys missing from the file keep
NEATConfig's defaults (the paper's values). neat-python's node `time_constant_*` keys (used only
by its CTRNNs) are accepted and ignored.
"""
from __future__ import annotations

import configparser
import dataclasses
import types
import typing
from pathlib import Path

from taichi_softbot.dataconf import from_dict
from taichi_softbot.errors import ConfigError

from .config import SECTIONS, NEATConfig

_IGNORED = {f"time_constant_{s}" for s in ("init_mean", "init_stdev", "init_type",
                                           "replace_rate", "mutate_rate", "mutate_power",
                                           "max_value", "min_value")}
_TRUE = ("1", "yes", "true", "on")
_FALSE = ("0", "no", "false", "off")


def _parse(key: str, raw: str, tp, where: str):
    """One INI string -> the field's type (bool, int, float, list of words, str)."""
    raw = raw.strip()
    origin = typing.get_origin(tp)
    if tp is bool:
        if raw.lower() in _TRUE:
            return True
        if raw.lower() in _FALSE:
            return False
        raise ConfigError(f"{where}: {key} must be True or False, got {raw!r}")
    if tp is int:
        try:
            return int(raw)
        except ValueError:
            raise ConfigError(f"{where}: {key} must be an integer, got {raw!r}") from None
    if tp is float or (origin in (typing.Union, types.UnionType)
                       and float in typing.get_args(tp)):
        if raw.lower() in ("none", "") and type(None) in typing.get_args(tp):
            return None
        try:
            return float(raw)
        except ValueError:
            raise ConfigError(f"{where}: {key} must be a number, got {raw!r}") from None
    if origin is list:
        return raw.split()
    if key == "structural_mutation_surer":
        low = raw.lower()
        return "true" if low in _TRUE else "false" if low in _FALSE else low
    return raw


def read_ini(path) -> NEATConfig:
    """NEATConfig from a neat-python INI file; one-line ConfigError for any problem."""
    path = Path(path)
    parser = configparser.ConfigParser(interpolation=None)
    try:
        with open(path) as fh:
            parser.read_file(fh)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except configparser.Error as exc:
        raise ConfigError(f"{path}: malformed INI: {str(exc).splitlines()[0]}") from None
    if not parser.has_section("NEAT"):
        raise ConfigError(f"{path}: no [NEAT] section")
    known_sections = set(SECTIONS.values())
    hints = typing.get_type_hints(NEATConfig)
    data: dict = {}
    for section in parser.sections():
        if section not in known_sections:
            raise ConfigError(f"{path}: unknown section [{section}]; allowed: "
                              f"{', '.join(sorted(known_sections))}")
        for key, raw in parser.items(section):
            where = f"{path} [{section}]"
            if key in _IGNORED and section == "DefaultGenome":
                continue
            if key not in SECTIONS:
                raise ConfigError(f"{where}: unknown key '{key}'")
            if SECTIONS[key] != section:
                raise ConfigError(f"{where}: key '{key}' belongs in [{SECTIONS[key]}]")
            data[key] = _parse(key, raw, hints[key], where)
    return from_dict(NEATConfig, data, prefix=f"{path}: ")


def write_ini(config: NEATConfig, path) -> None:
    """Write `config` as a neat-python-style INI file (our extra keys in [DefaultGenome])."""
    sections: dict[str, list[str]] = {}
    for f in dataclasses.fields(config):
        v = getattr(config, f.name)
        if isinstance(v, list):
            v = " ".join(v)
        elif v is None:
            v = "None"
        sections.setdefault(SECTIONS[f.name], []).append(f"{f.name} = {v}")
    order = ["NEAT", "DefaultGenome", "DefaultSpeciesSet", "DefaultStagnation",
             "DefaultReproduction"]
    text = "\n".join(f"[{s}]\n" + "\n".join(sections[s]) + "\n" for s in order)
    Path(path).write_text(text)
