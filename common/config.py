"""Typed, frozen parameter sets loaded from YAML with validation.

Every parameter of the project lives in a frozen dataclass whose fields carry their
limits in ``metadata`` (``gt``, ``ge``, ``lt``, ``le``).  ``load_yaml`` reads a file,
builds the dataclass (nested dataclasses, tuples and mappings included) and raises
``ConfigError`` naming the file and the dotted field on anything missing, unknown,
mistyped or out of range.  Both the firmware and the simulator use it, so it sits in
the leaf package.
"""

from __future__ import annotations

import dataclasses
import hashlib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A user mistake in a configuration file: names the file and the field."""

    def __init__(self, source: str, field: str, message: str) -> None:
        self.source, self.field, self.message = source, field, message
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {message}")


def bounded(*, gt: float | None = None, ge: float | None = None, lt: float | None = None,
            le: float | None = None, unit: str = "", default: Any = dataclasses.MISSING) -> Any:
    """A dataclass field with numeric bounds that ``build`` checks."""
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le, "unit": unit}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _check_bounds(value: float, meta: typing.Mapping[str, Any], source: str, path: str) -> None:
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    tests = (("gt", lambda b: value > b, ">"), ("ge", lambda b: value >= b, ">="),
             ("lt", lambda b: value < b, "<"), ("le", lambda b: value <= b, "<="))
    for key, ok, sym in tests:
        bound = meta.get(key)
        if bound is not None and not ok(bound):
            raise ConfigError(source, path, f"must be {sym} {bound}{unit}, got {value!r}")


def _convert(tp: Any, value: Any, source: str, path: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, source, path)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(args[0], value, source, path)
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(source, path, f"must be one of {list(allowed)}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(source, path, f"must be a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, source, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(source, path, f"must have {len(args)} elements, got {len(value)}")
        return tuple(_convert(a, v, source, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value,
                                                                                            strict=True)))
    if origin is dict:
        key_t, val_t = typing.get_args(tp)
        if not isinstance(value, dict):
            raise ConfigError(source, path, f"must be a mapping, got {type(value).__name__}")
        return types.MappingProxyType({_convert(key_t, k, source, path): _convert(val_t, v, source, f"{path}.{k}")
                                       for k, v in value.items()})
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, path, f"must be a number, got {value!r}")
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError(source, path, f"must be finite, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, path, f"must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, path, f"must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, path, f"must be a string, got {value!r}")
        return value
    return value


def build(cls: type[T], data: Any, source: str, path: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, validating every field."""
    if not isinstance(data, dict):
        raise ConfigError(source, path, f"must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f"{path}.{unknown[0]}" if path else unknown[0]
        raise ConfigError(source, where, f"unknown field (known: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, f in fields.items():
        sub = f"{path}.{name}" if path else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(source, sub, "missing")
            continue
        value = _convert(hints[name], data[name], source, sub)
        if isinstance(value, float | int) and not isinstance(value, bool):
            _check_bounds(value, f.metadata, source, sub)
        kwargs[name] = value
    try:
        obj = cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as exc:  # cross-field checks in __post_init__
        raise ConfigError(source, path, str(exc)) from None
    return obj


def replace_checked(obj: T, source: str, path: str, **changes: Any) -> T:
    """``dataclasses.replace(obj, **changes)`` with the checks ``build`` makes: a changed number must
    be finite and within its field's bounds, and the class's cross-field checks must pass; else a
    ``ConfigError`` naming ``source`` and ``path.field`` (``path``: where ``obj`` sits)."""
    fields = {f.name: f for f in dataclasses.fields(obj) if f.init}  # type: ignore[arg-type]
    for name, value in changes.items():
        sub = f"{path}.{name}" if path else name
        if name not in fields:
            raise ConfigError(source, sub, f"unknown field (known: {', '.join(sorted(fields))})")
        if isinstance(value, float | int) and not isinstance(value, bool):
            if value != value or value in (float("inf"), float("-inf")):
                raise ConfigError(source, sub, f"must be finite, got {value!r}")
            _check_bounds(value, fields[name].metadata, source, sub)
    try:
        return dataclasses.replace(obj, **changes)  # type: ignore[type-var]
    except ValueError as exc:  # cross-field checks in __post_init__
        raise ConfigError(source, path, str(exc)) from None


BASE_KEY = "base"   # a mapping file with this key is a merge patch over the file it names


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a missing or malformed file becomes a ConfigError. A top-level
    mapping with ``base: OTHER.yaml`` (relative to this file) is a JSON merge patch (RFC 7386)
    over that file: a mapping merges key by key, ``null`` removes the key, anything else
    replaces it. Relative paths inside the result are then relative to this file."""
    return _read_yaml(Path(path), ())


def _read_yaml(p: Path, seen: tuple[Path, ...]) -> Any:
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else ""
        raise ConfigError(str(p), where, f"invalid YAML: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(data, dict) or BASE_KEY not in data:
        return data
    base = data.pop(BASE_KEY)
    if not isinstance(base, str):
        raise ConfigError(str(p), BASE_KEY, f"must be a file name, got {base!r}")
    base_path = (p.parent / base).resolve()
    if base_path in seen or base_path == p.resolve():
        raise ConfigError(str(p), BASE_KEY, f"{base} is a base of itself")
    return merge_patch(_read_yaml(base_path, (*seen, p.resolve())), data)


def merge_patch(target: Any, patch: Any) -> Any:
    """RFC 7386 JSON merge patch of ``patch`` over ``target`` (new objects; inputs unchanged)."""
    if not isinstance(patch, dict):
        return patch
    out = dict(target) if isinstance(target, dict) else {}
    for key, value in patch.items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = merge_patch(out.get(key), value)
    return out


def load_yaml(cls: type[T], path: str | Path, section: str | None = None) -> T:
    """Load ``cls`` from a YAML file (optionally from one top-level ``section``)."""
    data = read_yaml(path)
    if section is not None:
        if not isinstance(data, dict) or section not in data:
            raise ConfigError(str(path), section, "missing")
        data = data[section]
    return build(cls, data, str(path), section or "")


def file_sha256(*paths: str | Path) -> str:
    """Hash of the given files' bytes, in order: identifies the config a result came from."""
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).read_bytes())
    return h.hexdigest()
