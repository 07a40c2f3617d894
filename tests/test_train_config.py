"""Config resolution: presets, TOML overrides, unknown keys and impossible settings."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from pctp_sumo.config import to_dict
from pctp_sumo.errors import PctpError
from pctp_sumo.model import PRESETS, build_model
from pctp_sumo.training.config import (
    PRESET_NAMES,
    TRAIN_PRESETS,
    RunConfig,
    resolve_config,
    run_config_from_dict,
)


def test_presets_pair_model_and_train():
    for name in ("tiny", "small", "paper"):
        run = resolve_config(name)
        assert run.model == PRESETS[name] and run.train == TRAIN_PRESETS[name] and run.preset == name
    paper = resolve_config("paper").train
    assert (paper.lr, paper.weight_decay, paper.epochs, paper.batch_size) == (5e-4, 1e-4, 64, 32)
    # fp32 by default: bf16 ("auto") did not measure faster in training on CPU (README)
    for name in PRESET_NAMES:
        assert resolve_config(name).train.precision == "fp32"


def test_toml_overrides_preset_key_by_key(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('preset = "tiny"\n[model]\nmethod = "qcnet"\npivot_schedule = [1, 3]\n[train]\nepochs = 5\n')
    run = resolve_config(p, horizon=30, seed=7)
    assert run.model.method == "qcnet" and run.model.pivot_schedule == (1, 3)
    assert run.model.hidden_dim == PRESETS["tiny"].hidden_dim
    assert run.train.epochs == 5 and run.train.horizon == 30 and run.train.seed == 7
    assert run.train.lr == TRAIN_PRESETS["tiny"].lr
    # config.json round trip
    assert run_config_from_dict(to_dict(run), "x") == run


@pytest.mark.parametrize(
    "text, match",
    [
        ("[model]\nhiden_dim = 3\n", r"unknown key 'hiden_dim' in \[model\]"),
        ("[train]\nepoch = 3\n", r"unknown key 'epoch' in \[train\]"),
        ("[optim]\nlr = 3\n", r"unknown key 'optim'"),
        ("[train]\nlr = 'fast'\n", r"train.lr must be a number"),
        ("[train]\nepochs = 0\n", r"train.epochs must be at least 1"),
        ("[model]\npivot_schedule = [6, 2]\n", r"pivot_schedule"),
        ('preset = "huge"\n', r"unknown preset 'huge'"),
    ],
)
def test_bad_toml_names_file_and_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(PctpError, match=match) as e:
        resolve_config(p)
    assert "bad.toml" in str(e.value) or "preset" in match


def test_objects_and_bad_names():
    run = RunConfig(model=dataclasses.replace(PRESETS["tiny"], method="mlp"), train=TRAIN_PRESETS["tiny"])
    assert resolve_config(run, seed=3).train.seed == 3
    assert resolve_config({"preset": "tiny", "train": {"epochs": 1}}).train.epochs == 1
    with pytest.raises(PctpError, match="neither a preset"):
        resolve_config("nope")
    with pytest.raises(PctpError, match="file not found"):
        resolve_config("missing.toml")
    with pytest.raises(PctpError, match="horizon"):
        resolve_config("tiny", horizon=0)


EVAL_TRAIN = sorted((Path(__file__).parents[1] / "eval" / "train").glob("*.toml"))


@pytest.mark.parametrize("path", EVAL_TRAIN, ids=[p.stem for p in EVAL_TRAIN])
def test_every_shipped_cell_config_loads_at_each_study_horizon(path):
    """The configs that README and ModelConfig numbers cite must stay loadable, at every horizon
    of the study (their pivot schedules must divide each)."""
    for horizon in (30, 60, 90, 120):
        run = resolve_config(path, horizon=horizon, seed=0)
        if run.model.method != "cv":
            build_model(run.model, 50, horizon)


def test_a_record_from_before_a_setting_existed_reads_as_what_it_did() -> None:
    """config.json written before the β-NLL lacks ``nll_scale_power``: those runs used the plain NLL."""
    saved = to_dict(resolve_config("small"))
    del saved["model"]["nll_scale_power"]
    assert resolve_config("small").model.nll_scale_power == 1.0
    assert run_config_from_dict(saved, "old config.json").model.nll_scale_power == 0.0
