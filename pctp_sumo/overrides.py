"""Command-line settings: ``--set section.key=value`` and the shortcuts that stand for one.

An override names a key of a TOML config or spec by its dotted path (``train.epochs``, ``model.method``,
``data.scenarios``, or a top-level key such as ``seeds``) and gives its value in TOML syntax
(``2``, ``1e-3``, ``true``, ``[0, 1]``, ``"bf16"``); a value that is not TOML is taken as a bare
string (``model.method=qcnet``). The value then goes through the same strict loading as the TOML
file, so an unknown key or a wrong type is refused in one line that names the ``--set``.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Final

from pctp_sumo.errors import PctpError

SET_FLAG: Final = "--set"


@dataclass(frozen=True)
class Override:
    """One ``--set``: the key's path (``("train", "epochs")``), its value, and the text as given."""

    path: tuple[str, ...]
    value: Any
    text: str

    @property
    def source(self) -> str:
        """How error messages name this override."""
        return f"{SET_FLAG} {self.text}"

    @property
    def key(self) -> str:
        return ".".join(self.path)

    def as_table(self) -> dict[str, Any]:
        """The override as the TOML table it stands for: ``{"train": {"epochs": 2}}``."""
        table: dict[str, Any] = {self.path[-1]: self.value}
        for name in reversed(self.path[:-1]):
            table = {name: table}
        return table


def _value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_override(text: str) -> Override:
    """``section.key=value`` → Override; a missing ``=`` or an empty key part is a PctpError."""
    key, sep, value = text.partition("=")
    path = tuple(part.strip() for part in key.split("."))
    if not sep or not all(path):
        raise PctpError(f"{SET_FLAG} {text}: expected section.key=value (e.g. train.epochs=2)")
    return Override(path, _value(value.strip()), text)


def parse_overrides(texts: Iterable[str]) -> list[Override]:
    return [parse_override(t) for t in texts]


def shortcut_overrides(pairs: Sequence[tuple[str, Any]]) -> list[Override]:
    """Overrides for the shortcut flags that were given: (``train.epochs``, 2) → ``--set train.epochs=2``;
    pairs whose value is None (flag not given) are left out."""
    out = []
    for key, value in pairs:
        if value is not None:
            out.append(Override(tuple(key.split(".")), value, f"{key}={value}"))
    return out


def apply_override(data: dict[str, Any], override: Override) -> dict[str, Any]:
    """A copy of ``data`` (a TOML document as dicts) with ``override`` set, tables created as needed;
    a path through a value that is not a table is a PctpError."""
    out = dict(data)
    node = out
    for i, name in enumerate(override.path[:-1]):
        child = node.get(name, {})
        if not isinstance(child, dict):
            where = ".".join(override.path[: i + 1])
            raise PctpError(f"{override.source}: {where} is a value, not a table")
        node[name] = dict(child)
        node = node[name]
    node[override.path[-1]] = override.value
    return out
