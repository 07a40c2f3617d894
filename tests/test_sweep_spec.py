"""A sweep spec is checked whole when it loads: every committed spec loads, and a typo in its
[model] or [train] table fails then, naming the spec and the cell, before any data is generated."""

from __future__ import annotations

from pathlib import Path

import pytest

from pctp_sumo.errors import PctpError
from pctp_sumo.sweep.spec import cell_config, load_spec, plan

EVAL = Path(__file__).parents[1] / "eval"
SPECS = sorted([*EVAL.glob("*.toml"), *EVAL.glob("tuning/*.toml")])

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


def test_method_train_gives_one_method_its_own_train_settings(tmp_path: Path) -> None:
    spec = tmp_path / "own.toml"
    spec.write_text(
        BASE.format(data=tmp_path / "data")
        + "[train]\nbatch_size = 4\nlr = 1.5e-3\n[method_train.qcnet]\nbatch_size = 16\nlr = 3e-3\n"
    )
    cells = {it.cell.method: it.cell for it in plan(load_spec(spec))}
    assert cell_config(load_spec(spec), cells["qcnet"])["train"] == {"batch_size": 16, "lr": 3e-3}
    assert cell_config(load_spec(spec), cells["pctp"])["train"] == {"batch_size": 4, "lr": 1.5e-3}


@pytest.mark.parametrize(
    "table, match",
    [
        ("[method_train.endpoint]\nlr = 1e-3\n", "method_train.endpoint: not a trained method"),
        ("[method_train.qcnet]\nseed = 3\n", "method_train.qcnet.seed is set by the grid"),
        ("[method_train.qcnet]\nbatchsize = 3\n", "unknown key 'batchsize' in \\[train\\]"),
        ("[method_train.qcnet]\nlr = -1.0\n", "lr"),
    ],
)
def test_a_bad_method_train_table_fails_when_the_spec_loads(tmp_path: Path, table: str, match: str) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(BASE.format(data=tmp_path / "data") + table)
    with pytest.raises(PctpError, match=f"bad.toml: .*{match}"):
        load_spec(spec)
    assert not (tmp_path / "data").exists()


def test_a_cells_ray_resources_are_its_own_threads(tmp_path: Path) -> None:
    from pctp_sumo.sweep.ray_cells import cell_resources

    spec = tmp_path / "own.toml"
    spec.write_text(
        BASE.format(data=tmp_path / "data") + "[train]\nthreads = 1\n[method_train.qcnet]\nthreads = 2\n"
    )
    loaded = load_spec(spec)
    cpus = {it.cell.method: cell_resources(loaded, it.cell)["num_cpus"] for it in plan(loaded)}
    assert cpus == {"pctp": 1, "qcnet": 2}
