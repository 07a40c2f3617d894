"""The warmup-stable-decay schedule: cool-down branches share the constant phase bit for bit, a
branch decays to 0 at s·(1 + fraction), a killed branch resumes to the same bits, the settings are
checked in one line each; and the weight average (``train.ema``)."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest
import torch

from pctp_sumo.errors import PctpError
from pctp_sumo.model import PRESETS, Predictor
from pctp_sumo.training import load_run, predict, resolve_config, train
from pctp_sumo.training.checkpoint import read_log_csv
from pctp_sumo.training.config import TRAIN_PRESETS, RunConfig, TrainConfig, total_steps
from pctp_sumo.training.schedule import branch_dir, branch_steps, wsd_lambda

# 8 train scenes at batch 4: an epoch of 2 steps; branches at 4 and 8 steps cool down over 2 and 4
WSD = {"schedule": "wsd", "cooldowns": (4, 8), "cooldown_fraction": 0.5, "steps_per_epoch": 2}


def _cfg(**train):
    return RunConfig(
        model=PRESETS["tiny"],
        train=dataclasses.replace(TRAIN_PRESETS["tiny"], warmup_steps=1, **{**WSD, **train}),
        preset="tiny",
    )


@pytest.fixture(scope="module")
def data(tmp_path_factory, write_dataset):
    return write_dataset(tmp_path_factory.mktemp("ds"), {"train": 8, "val": 4})


@pytest.fixture(scope="module")
def full(data, tmp_path_factory):
    """An uninterrupted run with branches at 4 and 8 steps."""
    return train(data, _cfg(), tmp_path_factory.mktemp("full") / "run", progress=False)


def _rows(run):
    return [{k: v for k, v in r.items() if k != "time_s"} for r in read_log_csv(run / "log.csv")]


def _ckpt(run, name="last.pt"):
    return torch.load(run / "checkpoints" / name, weights_only=True)


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k, v in a.items():
        torch.testing.assert_close(b[k], v, rtol=0, atol=0)


def test_wsd_multiplier():
    f = wsd_lambda(2, 10, 4)
    assert [f(k) for k in range(2)] == [0.5, 1.0]
    assert [f(k) for k in (2, 9, 10)] == [1.0, 1.0, 1.0]
    assert [f(k) for k in (11, 12, 13, 14, 20)] == [0.5, 1 - math.sqrt(0.5), 1 - math.sqrt(0.75), 0.0, 0.0]
    assert f(1_000_000) == 0.0 and wsd_lambda(2, None, 0)(1_000_000) == 1.0


def test_branches_are_run_folders_that_decay_to_zero(full, data):
    assert branch_steps(full) == [4, 8]
    trunk = _rows(full)
    assert [int(r["step"]) for r in trunk] == [2, 4, 6, 8]
    assert all(float(r["lr"]) == pytest.approx(TRAIN_PRESETS["tiny"].lr) for r in trunk)
    for s in (4, 8):
        branch = branch_dir(full, s)
        rows = _rows(branch)
        end = int(s * 1.5)
        assert int(rows[-1]["step"]) == end and float(rows[-1]["lr"]) == 0.0  # 0 by s·(1 + fraction)
        cool = [float(r["lr"]) for r in rows if int(r["step"]) > s]
        assert cool == sorted(cool, reverse=True) and cool[0] < TRAIN_PRESETS["tiny"].lr
        # the branch's log continues the trunk's rows up to its branch point
        assert rows[: s // 2] == [r for r in trunk if int(r["step"]) <= s]
        info = json.loads((branch / "config.json").read_text())
        assert info["train"]["branch_step"] == s and info["train"]["cooldowns"] == [4, 8]
        # best.pt is picked among the branch's own (cool-down) epochs
        assert _ckpt(branch, "best.pt")["step"] > s
        assert len(predict(branch, split="val", data=data)) == 4  # eval scores it like any run


def test_constant_phase_shared_bit_for_bit(full, data, tmp_path):
    """A run listing only the first branch has the same trunk to step 4 and the same branch there."""
    short = train(data, _cfg(cooldowns=(4,)), tmp_path / "short", progress=False)
    _same(_ckpt(full, "constant-000004.pt")["model"], _ckpt(short, "constant-000004.pt")["model"])
    _same(
        _ckpt(full, "constant-000004.pt")["optimizer"]["state"][0],
        _ckpt(short, "last.pt")["optimizer"]["state"][0],
    )
    _same(_ckpt(branch_dir(full, 4))["model"], _ckpt(branch_dir(short, 4))["model"])
    assert _rows(branch_dir(short, 4)) == _rows(branch_dir(full, 4))
    # the branch at 8 starts from the trunk's weights at 8, which its constant checkpoint holds
    _same(_ckpt(full, "constant-000008.pt")["model"], _ckpt(full)["model"])


@pytest.mark.parametrize("kill_at", [7, 13], ids=["in-trunk", "in-branch"])
def test_a_killed_run_resumes_to_the_same_bits(full, data, tmp_path, monkeypatch, kill_at):
    # loss calls: trunk 1-4, branch 4: 5-6, trunk 7-10, branch 8: 11-14
    calls = {"n": 0}
    original = Predictor.loss

    def interrupted(self, *args):
        calls["n"] += 1
        if calls["n"] == kill_at:
            raise KeyboardInterrupt
        return original(self, *args)

    monkeypatch.setattr(Predictor, "loss", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(data, _cfg(), tmp_path / "part", progress=False)
    monkeypatch.setattr(Predictor, "loss", original)
    part = tmp_path / "part"
    train(data, None, part, resume=True, progress=False)
    for run in (full, branch_dir(full, 4), branch_dir(full, 8)):
        mine = part / run.relative_to(full)
        assert _rows(mine) == _rows(run)
        _same(_ckpt(run)["model"], _ckpt(mine)["model"])
        _same(_ckpt(run, "best.pt")["model"], _ckpt(mine, "best.pt")["model"])
    # a branch folder resumes on its own too (its config.json says where it branched)
    train(data, None, branch_dir(part, 8), resume=True, progress=False)
    _same(_ckpt(branch_dir(full, 8))["model"], _ckpt(branch_dir(part, 8))["model"])


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"cooldowns": ()}, "must list at least one step"),
        ({"cooldowns": (8, 4)}, "positive and strictly increasing, got \\[8, 4\\]"),
        ({"cooldowns": (0, 4)}, "positive and strictly increasing"),
        ({"cooldowns": (4, 4)}, "positive and strictly increasing"),
        ({"cooldown_fraction": 0.0}, "cooldown_fraction must be in \\(0, 1\\), got 0.0"),
        ({"cooldown_fraction": 1.0}, "cooldown_fraction must be in \\(0, 1\\)"),
        ({"warmup_steps": 4}, "must start after the warm-up \\(4 steps\\), got 4"),
        ({"steps_per_epoch": 0}, "needs train.steps_per_epoch > 0"),
        ({"steps_per_epoch": 3}, "4 and its cool-down \\(2 steps\\) must be whole multiples"),
        ({"cooldown_fraction": 0.3}, "4 and its cool-down \\(1.2 steps\\) must be whole multiples"),
        ({"branch_step": 6}, "branch_step 6 is not one of train.cooldowns \\[4, 8\\]"),
        ({"schedule": "linear"}, "train.schedule must be one of cosine, wsd, got 'linear'"),
        ({"schedule": "cosine"}, "only for schedule = 'wsd'"),
        ({"ema": 1.0}, "train.ema must be in \\[0, 1\\)"),
    ],
)
def test_settings_are_checked_in_one_line(settings, message):
    with pytest.raises(ValueError, match=message) as e:
        TrainConfig(**{**WSD, "warmup_steps": 1, **settings})
    assert "\n" not in str(e.value)


def test_a_toml_config_with_bad_cooldowns_names_the_file(tmp_path):
    path = tmp_path / "wsd.toml"
    path.write_text('preset = "tiny"\n[train]\nschedule = "wsd"\ncooldowns = [8, 4]\nsteps_per_epoch = 2\n')
    with pytest.raises(PctpError, match=f"{path}.*strictly increasing"):
        resolve_config(path)


def test_run_length():
    assert total_steps(TrainConfig(**WSD), 2) == 8  # the trunk: to the last branch point
    assert total_steps(TrainConfig(**WSD, branch_step=4), 2) == 6
    assert total_steps(TrainConfig(**WSD, branch_step=8), 2) == 12
    assert total_steps(TrainConfig(epochs=7), 2) == 14
    with pytest.raises(ValueError, match="train.steps is not used with schedule = 'wsd'"):
        TrainConfig(**WSD, steps=10)


def test_ema_is_scored_and_resumes(data, tmp_path, monkeypatch):
    cfg = _cfg(ema=0.5, cooldowns=(4,))
    run = train(data, cfg, tmp_path / "ema", progress=False)
    best = _ckpt(branch_dir(run, 4), "best.pt")
    assert "ema" in best and any(not torch.equal(best["ema"][k], best["model"][k]) for k in best["model"])
    model, _ = load_run(branch_dir(run, 4))
    _same(best["ema"], model.state_dict())
    calls = {"n": 0}
    original = Predictor.loss

    def interrupted(self, *args):
        calls["n"] += 1
        if calls["n"] == 6:  # in the branch's second step
            raise KeyboardInterrupt
        return original(self, *args)

    monkeypatch.setattr(Predictor, "loss", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(data, cfg, tmp_path / "part", progress=False)
    monkeypatch.setattr(Predictor, "loss", original)
    train(data, None, tmp_path / "part", resume=True, progress=False)
    _same(_ckpt(branch_dir(run, 4))["ema"], _ckpt(branch_dir(tmp_path / "part", 4))["ema"])
    assert _rows(branch_dir(run, 4)) == _rows(branch_dir(tmp_path / "part", 4))
