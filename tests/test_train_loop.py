"""The trainer on the hand-made dataset: run folder, repeatability, resume = uninterrupted, NaN stop,
bad inputs, the no-weights constant-velocity path, and load_run/predict."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from pctp_sumo.data.reader import read_scenario
from pctp_sumo.errors import PctpError
from pctp_sumo.model import PRESETS, Predictor
from pctp_sumo.training import load_run, predict, train
from pctp_sumo.training.checkpoint import read_log_csv
from pctp_sumo.training.config import TRAIN_PRESETS, RunConfig
from pctp_sumo.training.optim import param_groups


def _cfg(epochs=3, train=None, **model):
    return RunConfig(
        model=dataclasses.replace(PRESETS["tiny"], **model),
        train=dataclasses.replace(TRAIN_PRESETS["tiny"], epochs=epochs, **(train or {})),
        preset="tiny",
    )


@pytest.fixture(scope="module")
def data(tmp_path_factory, write_dataset):
    return write_dataset(tmp_path_factory.mktemp("ds"), {"train": 8, "val": 4})


def _rows(run):
    return [{k: v for k, v in r.items() if k != "time_s"} for r in read_log_csv(run / "log.csv")]


def _weights(run, name="last.pt"):
    return torch.load(run / "checkpoints" / name, weights_only=True)["model"]


def test_run_folder_and_repeatable(data, tmp_path):
    a = train(data, _cfg(), tmp_path / "a", progress=False)
    info = json.loads((a / "config.json").read_text())
    assert info["model"]["method"] == "pctp" and info["horizon"] == 60 and info["seed"] == 2023
    assert info["data"] == str(data.resolve()) and "torch" in info["versions"]
    assert (a / "checkpoints" / "last.pt").is_file() and (a / "checkpoints" / "best.pt").is_file()
    rows = _rows(a)
    assert [r["epoch"] for r in rows] == ["1", "2", "3"]
    assert {"train_loss", "lr", "val_minFDE_6", "val_brier_minFDE_6", "val_minADE_1"} <= set(rows[0])
    assert (a / "train.log").read_text().count("epoch=") == 3
    # best.pt is the epoch with the lowest val brier-minFDE
    best_epoch = min(rows, key=lambda r: float(r["val_brier_minFDE_6"]))["epoch"]
    assert torch.load(a / "checkpoints" / "best.pt", weights_only=True)["epoch"] == int(best_epoch)
    # same seed -> same numbers; another seed -> other numbers
    b = train(data, _cfg(), tmp_path / "b", progress=False)
    assert _rows(b) == rows
    wa, wb = _weights(a), _weights(b)
    for k, v in wa.items():
        torch.testing.assert_close(wb[k], v, rtol=0, atol=0)
    c = train(data, _cfg(), tmp_path / "c", seed=5, progress=False)
    assert _rows(c)[0]["train_loss"] != rows[0]["train_loss"]


# the loss balance and the quantile clip carry state across steps (multipliers, the norm history)
BALANCED = {"loss_balance": "grad_norm", "balance_every": 1, "grad_clip_quantile": 0.5}


@pytest.mark.parametrize("train_settings", [{}, BALANCED], ids=["fixed", "balanced"])
def test_resume_continues_the_same_curve(data, tmp_path, monkeypatch, train_settings):
    cfg = _cfg(epochs=3, dropout=0.2, train=train_settings)
    full = train(data, cfg, tmp_path / "full", progress=False)
    calls = {"n": 0}
    original = Predictor.loss

    def interrupted(self, *args):
        calls["n"] += 1
        if calls["n"] > 2:  # 2 steps per epoch: stop in the second epoch
            raise KeyboardInterrupt
        return original(self, *args)

    monkeypatch.setattr(Predictor, "loss", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(data, cfg, tmp_path / "part", progress=False)
    monkeypatch.setattr(Predictor, "loss", original)
    part = tmp_path / "part"
    assert len(_rows(part)) == 1
    with pytest.raises(PctpError, match="already has checkpoints"):
        train(data, cfg, part, progress=False)
    with pytest.raises(PctpError, match="horizon 30, the run has 60"):
        train(data, None, part, horizon=30, resume=True, progress=False)
    # a contradicting config is refused, naming what differs; without one the run keeps its own
    with pytest.raises(PctpError, match=r"differs from the run.s \(model.dropout 0.2 → 0.0[;)]"):
        train(data, "tiny", part, resume=True, progress=False)
    train(data, None, part, resume=True, progress=False)
    if train_settings:
        rows = _rows(full)
        assert {"balance_cls", "balance_traj", "balance_spread", "train_clipped", "train_grad_norm"} <= set(
            rows[0]
        )
        assert float(rows[-1]["balance_cls"]) != 1.0
    assert _rows(part) == _rows(full)
    wf, wp = _weights(full), _weights(part)
    for k, v in wf.items():
        torch.testing.assert_close(wp[k], v, rtol=0, atol=0)


def test_nan_loss_stops_and_keeps_last_good_checkpoint(data, tmp_path, monkeypatch):
    calls = {"n": 0}
    original = Predictor.loss

    def poisoned(self, *args):
        calls["n"] += 1
        total, parts = original(self, *args)
        return (total * float("nan"), parts) if calls["n"] == 4 else (total, parts)

    monkeypatch.setattr(Predictor, "loss", poisoned)
    run = tmp_path / "nan"
    with pytest.raises(PctpError, match=r"not finite at epoch 2, step 4"):
        train(data, _cfg(epochs=3), run, progress=False)
    ckpt = torch.load(run / "checkpoints" / "last.pt", weights_only=True)
    assert ckpt["epoch"] == 1 and all(torch.isfinite(v).all() for v in ckpt["model"].values())
    assert len(_rows(run)) == 1
    # the run can be resumed once the cause is gone
    monkeypatch.setattr(Predictor, "loss", original)
    train(data, _cfg(epochs=3), run, resume=True, progress=False)
    assert len(_rows(run)) == 3


def test_bad_inputs(data, tmp_path, write_dataset):
    (tmp_path / "empty" / "train").mkdir(parents=True)
    with pytest.raises(PctpError, match="no scenarios"):
        train(tmp_path / "empty", "tiny", tmp_path / "r1", progress=False)
    with pytest.raises(PctpError, match="no such split"):
        train(tmp_path / "nothing", "tiny", tmp_path / "r1", progress=False)
    with pytest.raises(PctpError, match="pivot_schedule \\[1, 7\\]"):
        train(data, _cfg(pivot_schedule=(1, 7)), tmp_path / "r2", progress=False)
    assert not (tmp_path / "r2" / "config.json").exists()  # nothing written for an impossible config
    with pytest.raises(PctpError, match="horizon 80 exceeds the 60 recorded"):
        train(data, "tiny", tmp_path / "r3", horizon=80, progress=False)
    with pytest.raises(PctpError, match="nothing to resume"):
        train(data, "tiny", tmp_path / "r4", resume=True, progress=False)
    bad = tmp_path / "toml.toml"
    bad.write_text("[train]\nepoch = 1\n")
    with pytest.raises(PctpError, match="toml.toml: unknown key 'epoch'"):
        train(data, bad, tmp_path / "r5", progress=False)
    corrupt = write_dataset(tmp_path / "corrupt", {"train": 2, "val": 1})
    (corrupt / "val" / "val0000" / "log_map_archive_val0000.json").write_text("{")
    with pytest.raises(PctpError, match="log_map_archive_val0000.json"):
        train(corrupt, "tiny", tmp_path / "r6", progress=False)


def test_resume_refuses_a_changed_dataset(tmp_path, write_dataset, write_scenario):
    data = write_dataset(tmp_path / "ds", {"train": 4, "val": 2})
    run = train(data, _cfg(epochs=1), tmp_path / "run", progress=False)
    write_scenario(data / "train", "train0042", np.random.default_rng(42))
    with pytest.raises(PctpError, match="changed since this run started"):
        train(data, None, run, resume=True, progress=False)


def test_cv_is_evaluated_not_fitted_and_predict(data, tmp_path):
    run = train(data, _cfg(method="cv"), tmp_path / "cv", progress=False)
    rows = _rows(run)
    assert len(rows) == 1 and rows[0]["epoch"] == "0" and float(rows[0]["val_minFDE_6"]) > 0
    model, info = load_run(run)
    assert info.method == "cv" and info.run.model.method == "cv" and not model.training
    preds = predict(run, split="val")
    assert len(preds) == 4 and preds.loc.shape == (4, 6, 60, 2) and preds.prob.shape == (4, 6)
    np.testing.assert_allclose(preds.prob.sum(1), 1, atol=1e-5)
    assert preds.track_ids == ["1"] * 4 and preds.object_types == ["vehicle"] * 4
    assert preds.pivots is None
    # map frame: the targets are the focal track's recorded future
    world = preds.to_map_frame()
    sc = read_scenario(data / "val" / preds.scenario_ids[2] / f"scenario_{preds.scenario_ids[2]}.parquet")
    np.testing.assert_allclose(world.target[2], sc.focal_track.position[50:], atol=1e-3)
    scored = predict(run, split="val", all_scored=True)
    assert sorted(set(scored.track_ids)) == ["1", "2"] and len(scored) == 8


def test_pctp_predictions_carry_pivots(data, tmp_path):
    run = train(data, _cfg(epochs=1), tmp_path / "p", horizon=30, progress=False)
    preds = predict(run)
    assert preds.loc.shape == (4, 6, 30, 2) and preds.target.shape == (4, 30, 2)
    # the run's schedule (1, 2, 6) at a 30-step horizon
    assert [p.shape[2] for p in preds.pivots] == [1, 2, 6]
    world = preds.to_map_frame()
    assert world.pivots[0].shape == preds.pivots[0].shape


def test_no_weight_decay_on_biases_norms_embeddings():
    model = torch.nn.Sequential(torch.nn.Embedding(3, 4), torch.nn.Linear(4, 4), torch.nn.LayerNorm(4))
    model.register_parameter("h0", torch.nn.Parameter(torch.zeros(1, 4)))
    decay, no_decay = param_groups(model, 0.1)
    assert [p.shape for p in decay["params"]] == [torch.Size([4, 4])]
    assert len(no_decay["params"]) == 5 and no_decay["weight_decay"] == 0.0
