"""Strict config loading: unknown keys and wrong types are errors that name the file and key."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest

from pctp_sumo.config import load_dataclass, read_toml, to_dict
from pctp_sumo.errors import PctpError


@dataclass(frozen=True)
class Inner:
    steps: int = 10
    rate: float = 0.5


@dataclass(frozen=True)
class Outer:
    name: str
    mode: Literal["a", "b"] = "a"
    schedule: tuple[int, ...] = (1, 2, 6)
    inner: Inner = field(default_factory=Inner)
    inners: list[Inner] = field(default_factory=list)
    limit: int | None = None


def test_loads_nested_values_and_defaults():
    cfg = load_dataclass(
        Outer, {"name": "x", "schedule": [1, 3], "inner": {"rate": 2}, "inners": [{"steps": 3}]}, "r.toml"
    )
    assert cfg == Outer(name="x", schedule=(1, 3), inner=Inner(rate=2.0), inners=[Inner(steps=3)])
    assert isinstance(cfg.inner.rate, float)
    assert to_dict(cfg)["schedule"] == [1, 3]


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"name": "x", "nmae": 1}, "r.toml: unknown key 'nmae'"),
        ({"name": "x", "inner": {"stpes": 1}}, "unknown key 'stpes' in [inner]"),
        ({"name": "x", "mode": "c"}, "mode = 'c' is not one of"),
        ({"name": "x", "inner": {"steps": 1.5}}, "inner.steps must be an integer"),
        ({"name": "x", "inner": {"steps": True}}, "inner.steps must be an integer"),
        ({"name": "x", "schedule": [1, "2"]}, "schedule[1] must be an integer"),
        ({"name": 3}, "name must be a string"),
        ({}, "r.toml"),
    ],
)
def test_rejects_bad_input(data, message):
    with pytest.raises(PctpError, match=None) as err:
        load_dataclass(Outer, data, "r.toml")
    assert message in str(err.value)


def test_read_toml_errors_name_the_file(tmp_path):
    with pytest.raises(PctpError, match="missing.toml: file not found"):
        read_toml(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("a = [1,\n")
    with pytest.raises(PctpError, match="bad.toml: not valid TOML"):
        read_toml(bad)
