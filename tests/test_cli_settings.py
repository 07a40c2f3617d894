"""Runs shaped from the command line: ``--set`` and the shortcuts on ``train``/``eval``, the one-line
end-of-run summary (constant velocity included), and ``pctp-sumo list``."""

from __future__ import annotations

import json
import re

import pytest

from pctp_sumo.cli import main
from pctp_sumo.errors import PctpError
from pctp_sumo.overrides import apply_override, parse_override


def test_override_values_are_toml():
    assert parse_override("train.epochs=2").value == 2
    assert parse_override("train.lr=1e-3").value == 1e-3
    assert parse_override("model.method=qcnet").value == "qcnet"  # not TOML: a bare string
    assert parse_override('train.precision="bf16"').value == "bf16"
    assert parse_override("seeds=[0, 1]").value == [0, 1]
    assert parse_override("train.compile=true").value is True
    o = parse_override("data.scenarios=40")
    assert apply_override({"data": {"path": "d"}}, o) == {"data": {"path": "d", "scenarios": 40}}
    with pytest.raises(PctpError, match="expected section.key=value"):
        parse_override("=3")


def test_train_from_the_command_line(tmp_path, capsys, write_dataset):
    data = write_dataset(tmp_path / "ds", {"train": 4, "val": 2})
    out = tmp_path / "run"
    argv = ["train", "--data", str(data), "--config", "tiny", "--out", str(out), "--quiet"]
    assert (
        main([*argv, "--epochs", "1", "--set", "model.hidden_dim=8", "--batch-size", "2", "--lr", "0.01"])
        == 0
    )
    info = json.loads((out / "config.json").read_text())
    assert info["train"]["epochs"] == 1 and info["train"]["batch_size"] == 2
    assert info["train"]["lr"] == 0.01 and info["model"]["hidden_dim"] == 8
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert re.fullmatch(
        r"train: best val brier_minFDE_6 [\d.]+ at step 2 \(epoch 1 of 1\) -> .*run/checkpoints/best\.pt; "
        r"wall [\d.]+ s",
        line,
    ), line
    # extend the finished run by one epoch with the shortcut
    assert (
        main(["train", "--data", str(data), "--out", str(out), "--resume", "--quiet", "--epochs", "2"]) == 0
    )
    assert "(epoch " in capsys.readouterr().out
    assert json.loads((out / "config.json").read_text())["train"]["epochs"] == 2
    # --steps and the constant-velocity "training", which also ends with its line
    cv = tmp_path / "cv"
    assert main(["train", "--data", str(data), "--config", "tiny", "--out", str(cv), "--method", "cv"]) == 0
    assert re.search(
        r"train: best val brier_minFDE_6 [\d.]+ \(no weights: evaluated only\)", capsys.readouterr().out
    )
    steps = tmp_path / "steps"
    assert (
        main([*argv[:5], "--out", str(steps), "--quiet", "--steps", "3", "--set", "train.warmup_steps=5"])
        == 0
    )
    captured = capsys.readouterr()
    assert re.search(r"at step \d \(epoch \d of 3\)", captured.out)  # 1 step per epoch at batch 4
    assert "warning: train.warmup_steps = 5 is not shorter than the run (3 steps)" in captured.err
    # eval: the prediction batch may be set; the model may not
    assert main(["eval", "--run", str(out), "--batch-size", "1"]) == 0
    assert main(["eval", "--run", str(out), "--set", "model.hidden_dim=16"]) == 2
    assert "eval scores the trained model as it is" in capsys.readouterr().err


def test_list_names_every_preset_method_recipe_and_spec(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("tiny", "small", "paper", "pctp", "qcnet", "endpoint", "mlp", "cv"):
        assert re.search(rf"^  {name} +\S", out, re.MULTILINE), name
    for name in ("default", "long12s", "tiny", "smoke", "horizon_sweep"):
        assert re.search(rf"^  {name} +\S", out, re.MULTILINE), name
    assert "[2000/250/1000/1000 train/val/test/dev]" in out  # long12s's sizes
