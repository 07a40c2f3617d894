"""Property-based fuzzing of the CLI's inputs: recipe, config and spec values, and scenario tables.

The property, for every generated input: ``pctp-sumo`` exits 0 with a valid result, or exits 2 with
exactly one line ``pctp-sumo CMD: error: ...``; never a traceback (an exception out of ``main``), and
nothing written outside the output folder (and the cache). What a loader accepts must be valid too:
every number of a loaded recipe, config or spec finite and within 64 bits.

Each command is cut short once its input has been read, so that an example costs milliseconds: a
recipe goes to ``generate --workers 0`` (refused after the recipe is loaded), a config to ``train``
on a folder without data (refused after the config is resolved), a spec to ``sweep --report-only``
with no finished cells (refused after the spec is planned); a scenario table is drawn by ``viz``.

``PCTP_SUMO_FUZZ_EXAMPLES`` scales the example budget (default 1: a few seconds in CI; e.g. 50 for a
nightly run).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tomllib
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pctp_sumo.cli import main
from pctp_sumo.config import to_dict
from pctp_sumo.errors import PctpError
from pctp_sumo.generation.recipe import load_recipe
from pctp_sumo.sweep.spec import load_spec
from pctp_sumo.training.config import resolve_config

SCALE = max(1, int(os.environ.get("PCTP_SUMO_FUZZ_EXAMPLES", "1")))
FUZZ = settings(
    max_examples=40 * SCALE,
    deadline=None,
    derandomize=SCALE == 1,  # CI: the same examples every run; a nightly budget explores anew
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

# ----------------------------------------------------------------------------------------- values

FINITE_EDGES = st.sampled_from([0.0, -0.0, -1.0, 1e-300, 1e300, -1e300, 2.0**63, 0.5])
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    FINITE_EDGES,
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.sampled_from([0, -1, 1, 2**31, 2**32, 2**62, -(2**63)]),
)
NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])
VALUES = st.one_of(
    NONFINITE,  # first and as likely as every other kind: what a loader most often lets through
    FINITE_EDGES,
    NUMBERS,
    st.text(max_size=4),
    st.just(""),
    st.booleans(),
    st.lists(NUMBERS, max_size=3),
)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def _toml(data: dict[str, Any]) -> str:
    """A two-level dict as TOML (what the recipes, configs and specs here need)."""
    top = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    tables = [
        f"[{k}]\n" + "\n".join(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
        for k, v in data.items()
        if isinstance(v, dict)
    ]
    return "\n".join(top) + "\n\n" + "\n\n".join(tables) + "\n"


def _with(data: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    """``data`` with ``table.key`` (or top-level ``key``) set to ``value``."""
    table, _, name = key.rpartition(".")
    if not table:
        return {**data, name: value}
    return {**data, table: {**data.get(table, {}), name: value}}


# ------------------------------------------------------------------------------------------ check


def _check(argv: list[str], root: Path, out: Path) -> int:
    """Run ``argv`` in ``root``; assert the property; return the exit code."""
    before = {p for p in root.rglob("*")}
    err = io.StringIO()
    with contextlib.chdir(root), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)  # an exception here is the traceback the property forbids
    lines = err.getvalue().strip().splitlines()
    assert rc in (0, 2), (rc, lines)
    if rc == 2:
        assert len(lines) == 1 and lines[0].startswith(f"pctp-sumo {argv[0]}: error: "), lines
    allowed = (out, root / "cache")
    new = {p for p in root.rglob("*")} - before
    stray = [p for p in new if not any(p == a or a in p.parents for a in allowed)]
    assert not stray, f"written outside the output folder: {stray}"
    return rc


def _sane(data: Any, where: str = "") -> str | None:
    """None if every number in ``data`` (a loaded recipe, config or spec as plain data) is finite and
    fits 64 bits, else where one is not: what a loader accepts must be usable."""
    if isinstance(data, dict):
        return next((w for k, v in data.items() if (w := _sane(v, f"{where}.{k}"))), None)
    if isinstance(data, (list, tuple)):
        return next((w for i, v in enumerate(data) if (w := _sane(v, f"{where}[{i}]"))), None)
    if isinstance(data, float) and not math.isfinite(data):
        return f"{where} = {data}"
    if isinstance(data, int) and not isinstance(data, bool) and not -(2**63) <= data < 2**63:
        return f"{where} = {data}"
    return None


def _loaded(load: Any, *args: Any) -> Any:
    """What ``load(*args)`` returns as plain data, or None where it refuses (PctpError)."""
    try:
        return to_dict(load(*args))
    except PctpError:
        return None


def _root(base: Path) -> Path:
    root = base / uuid.uuid4().hex[:12]
    (root / "cache").mkdir(parents=True)
    return root


@pytest.fixture()
def cache_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path / "shared-cache"))
    return tmp_path


# ----------------------------------------------------------------------------------------- recipes

RECIPE_KEYS = [
    "seed", "warmup_s", "scenarios_per_run", "record_margin", "record_limit", "name", "networks",
    "demand.density", "demand.passenger", "demand.behaviour_variants", "demand.speed_factor",
    "window.history", "window.future", "window.stride", "window.map_radius", "window.focal_per_window",
    "scenarios.train", "scenarios.val",
]  # fmt: skip


@FUZZ
@given(key=st.sampled_from(RECIPE_KEYS), value=VALUES)
def test_recipe_values(cache_env: Path, tiny_recipe: str, key: str, value: Any) -> None:
    root = _root(cache_env)
    recipe = root / "recipe.toml"
    recipe.write_text(_toml(_with(tomllib.loads(tiny_recipe), key, value)))
    out = root / "out"
    # --workers 0 stops a recipe that loads before anything is simulated or written
    argv = ["generate", "--quiet", "--recipe", str(recipe), "--out", str(out), "--workers", "0"]
    assert _check(argv, root, out) == 2 and not out.exists()
    assert _sane(_loaded(lambda p: load_recipe(p)[0], recipe)) is None


@FUZZ
@given(
    scenarios=NUMBERS.filter(lambda v: isinstance(v, int)), seed=NUMBERS.filter(lambda v: isinstance(v, int))
)
def test_generate_flags(cache_env: Path, scenarios: int, seed: int) -> None:
    root = _root(cache_env)
    out = root / "out"
    argv = ["generate", "--quiet", "--out", str(out), "--workers", "0"]
    assert _check([*argv, "--scenarios", str(scenarios), "--seed", str(seed)], root, out) == 2
    assert not out.exists()


# ----------------------------------------------------------------------------------------- configs

CONFIG_KEYS = [
    "train.lr", "train.grad_clip", "train.grad_clip_quantile", "train.weight_decay", "train.epochs",
    "train.batch_size", "train.seed", "train.num_history", "train.horizon", "train.threads",
    "train.cache_workers", "train.warmup_steps", "train.precision", "model.hidden_dim",
    "model.num_modes", "model.pivot_schedule", "model.dropout", "model.method", "preset",
]  # fmt: skip


@FUZZ
@given(key=st.sampled_from(CONFIG_KEYS), value=VALUES)
def test_config_values(cache_env: Path, key: str, value: Any) -> None:
    root = _root(cache_env)
    config = root / "c.toml"
    config.write_text(_toml(_with({"preset": "tiny"}, key, value)))
    out = root / "run"
    # a folder without data stops a config that resolves before anything is trained or written
    argv = ["train", "--quiet", "--data", str(root / "nodata"), "--out", str(out), "--config", str(config)]
    assert _check(argv, root, out) == 2
    assert not (out / "config.json").exists()
    assert _sane(_loaded(resolve_config, config)) is None


# ------------------------------------------------------------------------------------------- specs

SPEC_KEYS = [
    "horizons_s", "seeds", "workers", "schedule", "schedule_horizon", "methods", "title", "preset",
    "runs", "split", "train.lr", "train.epochs", "model.hidden_dim", "data.path", "data.scenarios",
    "data.seed",
]  # fmt: skip


@FUZZ
@given(key=st.sampled_from(SPEC_KEYS), value=VALUES)
def test_spec_values(cache_env: Path, key: str, value: Any) -> None:
    root = _root(cache_env)
    base = {"preset": "tiny", "methods": ["cv"], "horizons_s": [3], "runs": str(root / "cells")}
    spec = root / "spec.toml"
    spec.write_text(_toml(_with({**base, "data": {"path": str(root / "nodata")}}, key, value)))
    out = root / "report"
    # --report-only with no finished cell stops a spec that loads and plans before anything is trained
    assert _check(["sweep", str(spec), "--report-only", "--out", str(out)], root, out) == 2
    assert not out.exists()
    assert _sane(_loaded(load_spec, spec)) is None


# --------------------------------------------------------------------------------- scenario tables

COLUMNS = ["position_x", "position_y", "velocity_x", "heading", "timestep", "num_timestamps"]
EDITS = st.lists(
    st.one_of(
        st.tuples(st.just("duplicate"), st.integers(0, 500), st.integers(1, 5)),
        st.tuples(st.just("drop"), st.integers(0, 500), st.integers(1, 50)),
        st.tuples(st.just("reorder"), st.integers(0, 2**32 - 1)),
        st.tuples(
            st.just("value"),
            st.sampled_from(
                ["position_x", "position_y", "velocity_x", "heading", "timestep", "num_timestamps"]
            ),
            st.integers(0, 500),
            NUMBERS,
        ),
    ),
    min_size=1,
    max_size=3,
)


def _edited(table: pa.Table, edits: list[tuple]) -> pa.Table:
    for edit in edits:
        n = table.num_rows
        if edit[0] == "duplicate" and n:
            table = pa.concat_tables([table, table.slice(edit[1] % n, edit[2])])
        elif edit[0] == "drop" and n:
            keep = np.ones(n, bool)
            keep[edit[1] % n : edit[1] % n + edit[2]] = False
            table = table.filter(pa.array(keep))
        elif edit[0] == "reorder":
            table = table.take(pa.array(np.random.default_rng(edit[1]).permutation(n)))
        elif edit[0] == "value" and n:
            _, column, row, value = edit
            values = table.column(column).to_numpy().astype(np.float64)
            with np.errstate(all="ignore"):
                values[row % n] = float(value)
            field = table.schema.field(column)
            arr = pa.array(values)
            if (
                pa.types.is_integer(field.type)
                and np.isfinite(values).all()
                and (values == np.round(values)).all()
            ):
                if np.abs(values).max() < 2**62:
                    arr = pa.array(values.astype(np.int64))
            table = table.set_column(table.schema.get_field_index(column), column, arr)
    return table


@settings(FUZZ, max_examples=5 * SCALE)
@given(edits=EDITS)
def test_scenario_tables(cache_env: Path, write_scenario, edits: list[tuple]) -> None:
    root = _root(cache_env)
    d = write_scenario(root / "data" / "val", "val0000", np.random.default_rng(0))
    path = d / "scenario_val0000.parquet"
    table = _edited(pq.read_table(path), edits)
    pq.write_table(table, path)
    out = root / "pic"
    png = out / "a.png"
    out.mkdir()
    if _check(["viz", str(d), "--out", str(png)], root, out) == 0:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (why := _not_av2(table)) is None, f"read and drawn although {why}"


def _not_av2(table: pa.Table) -> str | None:
    """Why ``table`` is not a usable AV2 scenario (an oracle independent of the reader), or None."""
    df = table.to_pandas()
    t, n = df["timestep"].to_numpy(np.float64), df["num_timestamps"].to_numpy(np.float64)
    if df.duplicated(["track_id", "timestep"]).any():
        return "a (track, timestep) is duplicated"
    if (t != np.round(t)).any() or (t < 0).any() or (t >= n).any():
        return "a timestep is not a whole number inside the scenario"
    for c in ("position_x", "position_y", "velocity_x", "heading"):
        v = df[c].to_numpy(np.float64)
        if not np.isfinite(v).all() or (c.startswith("position") and (np.abs(v) > 1e7).any()):
            return f"{c} is not finite or implausibly large"
    return None
