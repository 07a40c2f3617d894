"""Strict loading of TOML recipes and configs into typed dataclasses.

Every recipe/config in pctp-sumo is a (nested) frozen dataclass. ``load_dataclass`` builds one from a
plain dict and refuses unknown keys and values of the wrong type, naming the source file and the key,
so that a typo in a recipe is an error rather than a silently ignored setting.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from pctp_sumo.constants import MAX_SEED, MAX_WORKERS
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import read_text

T = TypeVar("T")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing or malformed file raises PctpError naming it."""
    path = Path(path)
    text = read_text(path, "a TOML file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise PctpError(f"{path}: not valid TOML: {e}") from None


def load_dataclass(cls: type[T], data: dict[str, Any], source: str = "<config>", prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and wrong types raise PctpError.

    Missing keys take the dataclass defaults. Nested dataclasses, ``list[...]``/``tuple[...]`` of
    scalars or dataclasses, ``X | None`` and ``Literal[...]`` are supported.
    """
    if not isinstance(data, dict):
        raise PctpError(f"{source}: [{prefix or 'top level'}] must be a table, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f" in [{prefix}]" if prefix else ""
        raise PctpError(
            f"{source}: unknown key {unknown[0]!r}{where}; known keys: {', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        kwargs[name] = _convert(hints[name], value, source, key)
    try:
        obj = cls(**kwargs)
    except TypeError as e:  # a required field is missing
        raise PctpError(f"{source}: {e}") from None
    except (ValueError, OverflowError) as e:  # __post_init__ validation
        raise PctpError(f"{source}: {e}") from None
    return obj


def _convert(tp: Any, value: Any, source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, source, key)
            except PctpError as e:
                errors.append(str(e))
        raise PctpError(errors[0] if errors else f"{source}: {key}: bad value {value!r}")
    if origin is typing.Literal:
        if value not in args:
            choices = ", ".join(repr(a) for a in args)
            raise PctpError(f"{source}: {key} = {value!r} is not one of {choices}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise PctpError(f"{source}: {key} must be a list, got {value!r}")
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, source, f"{key}[{i}]") for i, v in enumerate(value))
        if origin is tuple:
            if len(args) != len(value):
                raise PctpError(f"{source}: {key} must have {len(args)} items, got {len(value)}")
            return tuple(_convert(a, v, source, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
        return [_convert(args[0], v, source, f"{key}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise PctpError(f"{source}: {key} must be a table, got {value!r}")
        return {k: _convert(args[1], v, source, f"{key}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        return load_dataclass(tp, value, source, key)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise PctpError(f"{source}: {key} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise PctpError(f"{source}: {key} = {value!r} is not a finite number")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise PctpError(f"{source}: {key} must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise PctpError(f"{source}: {key} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise PctpError(f"{source}: {key} must be a string, got {value!r}")
        return value
    if tp is Any:
        return value
    raise PctpError(f"{source}: {key}: unsupported config type {tp!r}")


def check_seed(name: str, value: int) -> None:
    """ValueError unless ``value`` is a seed in [0, MAX_SEED]."""
    if not 0 <= value <= MAX_SEED:
        raise ValueError(f"{name} = {value} is not a seed in [0, {MAX_SEED}]")


def check_workers(name: str, value: int, low: int = 0) -> None:
    """ValueError unless ``low <= value <= MAX_WORKERS`` (a count of processes or threads)."""
    if not low <= value <= MAX_WORKERS:
        raise ValueError(f"{name} = {value} is outside [{low}, {MAX_WORKERS}]")


def to_dict(obj: Any) -> Any:
    """A dataclass as plain data (tuples become lists), for JSON/TOML dumps of resolved configs."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj
