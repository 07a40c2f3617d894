"""A sweep spec is checked whole when it loads: every committed spec loads, and a typo in its
[model] or [train] table fails then, naming the spec and the cell, before any data is generated."""

from __future__ import annotations

from pathlib import Path

import pytest

from pctp_sumo.errors import PctpError
from pctp_sumo.sweep.spec import load_spec, plan

SPECS = sorted((Path(__file__).parents[1] / "eval").glob("*.toml"))

BASE = """
preset = "tiny"
horizons_s = [3]
methods = ["pctp", "qcnet"]
[data]
path = "{data}"
recipe = "datasets/tiny.toml"
"""


@pytest.mark.parametrize("path", SPECS, ids=[p.stem for p in SPECS])
def test_every_committed_spec_loads(path: Path) -> None:
    assert plan(load_spec(path))


@pytest.mark.parametrize(
    "table, match",
    [
        ("[train]\nepochz = 3\n", "unknown key 'epochz' in \\[train\\]"),
        ("[model]\nhidden_dimm = 64\n", "unknown key 'hidden_dimm' in \\[model\\]"),
        ("[train]\nlr = 'fast'\n", "lr"),
    ],
)
def test_a_bad_model_or_train_setting_fails_when_the_spec_loads(
    tmp_path: Path, table: str, match: str
) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(BASE.format(data=tmp_path / "data") + table)
    with pytest.raises(PctpError, match=f"bad.toml: .*{match}"):
        load_spec(spec)
    assert not (tmp_path / "data").exists()  # nothing generated
