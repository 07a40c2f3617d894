"""Resume that keeps its word: checkpoints every N steps, a mid-epoch resume that continues the curve
an uninterrupted run draws (weights bit for bit), ``--resume`` after a stop before the first
checkpoint, a run of ``train.steps`` steps, and a finished run extended to more epochs or steps."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
import torch

from pctp_sumo.errors import PctpError
from pctp_sumo.model import PRESETS, Predictor
from pctp_sumo.overrides import parse_overrides
from pctp_sumo.training import train
from pctp_sumo.training.checkpoint import read_log_csv
from pctp_sumo.training.config import TRAIN_PRESETS, RunConfig
from pctp_sumo.training.optim import cosine_lambda


def _cfg(epochs=2, **train_settings):
    return RunConfig(
        model=dataclasses.replace(PRESETS["tiny"], dropout=0.2),  # the RNG matters: dropout draws from it
        train=dataclasses.replace(TRAIN_PRESETS["tiny"], epochs=epochs, **train_settings),
        preset="tiny",
    )


@pytest.fixture(scope="module")
def data(tmp_path_factory, write_dataset):
    return write_dataset(tmp_path_factory.mktemp("ds"), {"train": 8, "val": 4})


def _rows(run):
    return [{k: v for k, v in r.items() if k != "time_s"} for r in read_log_csv(run / "log.csv")]


def _ckpt(run):
    return torch.load(run / "checkpoints" / "last.pt", weights_only=True)


def _same_weights(a, b):
    wa, wb = _ckpt(a)["model"], _ckpt(b)["model"]
    for k, v in wa.items():
        torch.testing.assert_close(wb[k], v, rtol=0, atol=0)


def _stop_after(monkeypatch, n: int):
    """Make the n+1-th loss call raise KeyboardInterrupt (as Ctrl-C in step n + 1)."""
    calls = {"n": 0}
    original = Predictor.loss

    def interrupted(self, *args):
        calls["n"] += 1
        if calls["n"] > n:
            raise KeyboardInterrupt
        return original(self, *args)

    monkeypatch.setattr(Predictor, "loss", interrupted)
    return original


def test_mid_epoch_resume_is_the_uninterrupted_run(data, tmp_path, monkeypatch, capsys):
    # 8 train scenes at batch 4: 2 batches per pass; epochs of 5 steps span 3 passes, and a checkpoint
    # every 3 steps lands mid-epoch (step 3: epoch 1, batch 3 in the second pass; step 9: epoch 2)
    cfg = _cfg(epochs=2, steps_per_epoch=5, checkpoint_every=3, grad_clip_quantile=0.5)
    full = train(data, cfg, tmp_path / "full", progress=False)
    part = tmp_path / "part"
    original = _stop_after(monkeypatch, 4)  # stopped in step 5: the last checkpoint is step 3's
    with pytest.raises(KeyboardInterrupt):
        train(data, cfg, part, progress=False)
    assert "--resume continues from the checkpoint at step 3" in capsys.readouterr().err
    ckpt = _ckpt(part)
    assert (ckpt["epoch"], ckpt["batch"], ckpt["step"]) == (0, 3, 3)
    assert not (part / "log.csv").exists()  # no epoch finished
    monkeypatch.setattr(Predictor, "loss", original)
    _stop_after(monkeypatch, 5)  # resumed at step 4, stopped again in step 9 (checkpoint at step 6)
    with pytest.raises(KeyboardInterrupt):
        train(data, None, part, resume=True, progress=False)
    assert (_ckpt(part)["epoch"], _ckpt(part)["batch"], _ckpt(part)["step"]) == (1, 1, 6)
    monkeypatch.setattr(Predictor, "loss", original)
    train(data, None, part, resume=True, progress=False)
    assert _rows(part) == _rows(full)
    _same_weights(full, part)


def test_resume_before_the_first_checkpoint_starts_again(data, tmp_path, monkeypatch, capsys):
    cfg = _cfg(epochs=1, checkpoint_every=0)
    full = train(data, cfg, tmp_path / "full", progress=False)
    part = tmp_path / "part"
    original = _stop_after(monkeypatch, 1)
    with pytest.raises(KeyboardInterrupt):
        train(data, cfg, part, progress=False)
    assert "before the first checkpoint" in capsys.readouterr().err
    monkeypatch.setattr(Predictor, "loss", original)
    train(data, None, part, resume=True, progress=False)  # not "nothing to resume"
    assert _rows(part) == _rows(full)
    _same_weights(full, part)
    with pytest.raises(PctpError, match="nothing to resume"):  # a folder with no run at all
        train(data, None, tmp_path / "never", resume=True, progress=False)


def test_steps_cut_the_run_and_extension(data, tmp_path, capsys):
    # train.steps = 3 at 2 steps per epoch: two epochs, the second partial, both logged and evaluated
    run = train(data, _cfg(epochs=50, steps=3), tmp_path / "s", progress=False)
    rows = _rows(run)
    assert [(r["epoch"], r["step"]) for r in rows] == [("1", "2"), ("2", "3")]
    assert rows[-1]["val_brier_minFDE_6"] != ""
    # a finished 2-epoch run extended to 4 epochs: the cosine is the 8-step one from step 4 on
    base = train(data, _cfg(epochs=2), tmp_path / "e", progress=False)
    assert float(_rows(base)[-1]["lr"]) == pytest.approx(0.0, abs=1e-12)
    train(data, None, base, resume=True, progress=False, overrides=parse_overrides(["train.epochs=4"]))
    rows = _rows(base)
    assert [r["epoch"] for r in rows] == ["1", "2", "3", "4"]
    lr = TRAIN_PRESETS["tiny"].lr
    f = cosine_lambda(8, 0)
    assert float(rows[2]["lr"]) == pytest.approx(lr * f(6))
    assert float(rows[3]["lr"]) == pytest.approx(0.0, abs=1e-12)
    info = json.loads((base / "config.json").read_text())
    assert info["train"]["epochs"] == 4 and info["resumed"] == [{"epochs": [2, 4]}]
    # ... then by steps: 10 steps in all, the last epoch cut at 2 of its 2
    train(data, None, base, resume=True, progress=False, overrides=parse_overrides(["train.steps=9"]))
    rows = _rows(base)
    assert [(r["epoch"], r["step"]) for r in rows][-1] == ("5", "9")
    assert math.isfinite(float(rows[-1]["lr"]))
    # nothing else may change on resume
    with pytest.raises(PctpError, match=r"differ from the run's \(train.lr"):
        train(data, None, base, resume=True, progress=False, overrides=parse_overrides(["train.lr=1.0"]))


def test_warmup_longer_than_the_run_is_warned(data, tmp_path, capsys):
    train(data, _cfg(epochs=1, warmup_steps=50), tmp_path / "w", progress=False)
    err = capsys.readouterr().err
    assert "warning: train.warmup_steps = 50 is not shorter than the run (2 steps)" in err
