"""Plain dataclasses <-> YAML dicts, with one-line errors for unknown keys and wrong types.

Shared by presets (physics) and run configs (evolution) so both refuse bad input the same way.
"""
from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

import yaml

from .errors import ConfigError


def load_yaml(path, err=ConfigError) -> dict:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise err(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise err(f"{path}: not a text file (not UTF-8)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark else ""
        raise err(f"{path}: malformed YAML{at}: {getattr(exc, 'problem', exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise err(f"{path}: expected a mapping of keys at the top level")
    return data


def _coerce(value: Any, tp, key: str, err):
    """Check (and gently convert: int -> float, list -> tuple) `value` against type `tp`."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        last = None
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, key, err)
            except err as exc:
                last = exc
        raise last or err(f"{key}: bad value {value!r}")
    if origin is Literal:
        allowed = get_args(tp)
        if isinstance(value, bool):  # YAML 1.1 reads off/on/no/yes as booleans
            spelled = [w for w in (("off", "no", "false") if not value else ("on", "yes", "true"))
                       if w in allowed]
            value = spelled[0] if spelled else value
        if value not in allowed:
            raise err(f"{key}: {value!r} is not allowed; allowed: "
                      f"{', '.join(repr(a) for a in allowed)}")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise err(f"{key}: expected a mapping, got {value!r}")
        return from_dict(tp, value, prefix=key + ".", err=err)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise err(f"{key}: expected a list, got {value!r}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise err(f"{key}: expected {len(args)} values, got {len(value)}")
            return tuple(_coerce(v, a, f"{key}[{i}]", err) for i, (v, a) in enumerate(zip(value, args)))
        inner = args[0] if args else Any
        out = [_coerce(v, inner, f"{key}[{i}]", err) for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise err(f"{key}: expected a mapping, got {value!r}")
        return dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise err(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str):  # PyYAML reads 1.0e6 (no sign in the exponent) as a string
            try:
                return float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise err(f"{key}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise err(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise err(f"{key}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls, data: dict, prefix: str = "", err=ConfigError):
    """Build dataclass `cls` from `data`; unknown keys and wrong types raise `err` (one line)."""
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        raise err(f"unknown key '{prefix}{unknown[0]}'; allowed: {', '.join(sorted(names))}")
    kwargs = {k: _coerce(v, hints[k], prefix + k, err) for k, v in data.items()}
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if callable(check):
        check()
    return obj


def to_dict(obj) -> dict:
    """A dataclass as plain YAML-safe data (tuples become lists)."""
    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    return plain(obj)


def parse_override(text: str, err=ConfigError) -> tuple[list[str], Any]:
    """'a.b=value' -> (['a', 'b'], value parsed as YAML)."""
    if "=" not in text:
        raise err(f"override '{text}' is not of the form key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise err(f"override '{text}' has an empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key.split("."), value


def apply_overrides(data: dict, overrides, err=ConfigError) -> dict:
    """Apply 'key.sub=value' overrides to a nested dict (a copy)."""
    import copy
    out = copy.deepcopy(data)
    for text in overrides or ():
        path, value = parse_override(text, err)
        set_path(out, path, value, err, what=f"override '{text}'")
    return out


def set_path(data: dict, path: list[str], value, err=ConfigError, what: str = "") -> dict:
    """data[p0][p1]... = value, creating missing sections (in place)."""
    node = data
    for p in path[:-1]:
        nxt = node.get(p)
        if nxt is None:
            nxt = node[p] = {}
        if not isinstance(nxt, dict):
            raise err(f"{what or '.'.join(path)}: '{p}' is not a section")
        node = nxt
    node[path[-1]] = value
    return data
