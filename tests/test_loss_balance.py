"""The loss balance (equal encoder gradients per term) and the quantile gradient clip."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from model_fixtures import synthetic_batch, tiny_model

from pctp_sumo.errors import PctpError
from pctp_sumo.training.balance import BALANCE_RATE, MAX_MULTIPLIER, LossBalance, encoder_grad_norms
from pctp_sumo.training.config import TRAIN_PRESETS, resolve_config
from pctp_sumo.training.optim import clip_gradients


def _log_spread(norms: dict[str, float]) -> float:
    return math.log(max(norms.values()) / min(norms.values()))


def test_update_moves_toward_the_geometric_mean() -> None:
    b = LossBalance()
    b.update({"a": 1.0, "b": 100.0, "c": 10.0})
    # the ideal multipliers are 10, 0.1, 1; the first update takes BALANCE_RATE of the log-way there
    assert b.multipliers["a"] == pytest.approx(10.0**BALANCE_RATE)
    assert b.multipliers["b"] == pytest.approx(10.0**-BALANCE_RATE)
    assert b.multipliers["c"] == pytest.approx(1.0)
    assert b.last_norms == {"a": 1.0, "b": 100.0, "c": 10.0}  # what the step had (multipliers 1)
    assert b.spread() == pytest.approx(100.0)
    for _ in range(40):  # the same norms again and again: the multipliers converge to the ideal ones
        b.update({"a": 1.0, "b": 100.0, "c": 10.0})
    assert b.multipliers == pytest.approx({"a": 10.0, "b": 0.1, "c": 1.0})
    assert b.spread() == pytest.approx(1.0)


def test_vanished_terms_are_skipped_and_multipliers_capped() -> None:
    b = LossBalance()
    b.update({"a": 1.0, "b": 0.0, "c": math.nan})  # fewer than two live terms: nothing to balance
    assert b.multipliers == {}
    for _ in range(60):
        b.update({"a": 1e-9, "b": 1.0})
    assert b.multipliers["a"] == pytest.approx(MAX_MULTIPLIER)
    assert b.multipliers["b"] == pytest.approx(1 / MAX_MULTIPLIER)


def test_one_update_halves_the_log_spread_on_the_real_model() -> None:
    """Each term's encoder gradient is linear in its multiplier, so on the same batch and weights one
    update takes the spread of the terms' encoder gradients from S to S^(1 - BALANCE_RATE)."""
    torch.manual_seed(0)
    model = tiny_model("pctp")
    batch = synthetic_batch(4)
    pred = model(batch)
    terms = model.loss_terms(batch, pred)
    assert {"pivot_1", "traj", "cls"} <= set(terms)
    before = encoder_grad_norms(model, terms)
    assert all(v > 0 for v in before.values())
    balance = LossBalance()
    balance.update(before)
    # the same batch, the weighted loss the training step would use: each term's own gradient
    after = {k: v * balance.multipliers[k] for k, v in encoder_grad_norms(model, terms).items()}
    assert _log_spread(after) == pytest.approx((1 - BALANCE_RATE) * _log_spread(before), rel=1e-5)
    # and the total loss is that weighting of the terms
    total, parts = model.loss(batch, pred, balance.weights())
    weighted = sum(float(parts[k]) * balance.multipliers[k] for k in parts)
    assert float(total.detach()) == pytest.approx(weighted, rel=1e-6)


def _model_with_grads(scale: float) -> torch.nn.Module:
    net = torch.nn.Linear(3, 2)
    for p in net.parameters():
        p.grad = torch.full_like(p, scale)
    return net


def test_fixed_clip_and_quantile_clip() -> None:
    fixed = dataclasses.replace(TRAIN_PRESETS["small"], grad_clip=1.0)
    net = _model_with_grads(1.0)  # 8 gradient entries of 1: norm sqrt(8)
    norm, limit = clip_gradients(net, fixed, [])
    assert norm == pytest.approx(math.sqrt(8)) and limit == 1.0
    assert float(torch.nn.utils.get_total_norm([p.grad for p in net.parameters()])) == pytest.approx(1.0)

    off = dataclasses.replace(fixed, grad_clip=0.0)  # neither limit set: nothing is clipped
    net = _model_with_grads(1.0)
    assert clip_gradients(net, off, []) == (pytest.approx(math.sqrt(8)), math.inf)
    assert float(net.weight.grad[0, 0]) == 1.0

    quantile = dataclasses.replace(fixed, grad_clip_quantile=0.5)
    history = [1.0, 2.0, 3.0, 4.0]
    net = _model_with_grads(1.0)
    norm, limit = clip_gradients(net, quantile, history)
    assert history[-1] == pytest.approx(math.sqrt(8))  # this step's norm joins the history
    assert limit == pytest.approx(float(np.quantile([1, 2, 3, 4, math.sqrt(8)], 0.5)))
    assert float(torch.nn.utils.get_total_norm([p.grad for p in net.parameters()])) == pytest.approx(limit)
    # a norm below the quantile is left alone
    net = _model_with_grads(0.1)
    norm, limit = clip_gradients(net, quantile, history)
    assert norm < limit
    assert float(net.weight.grad[0, 0]) == pytest.approx(0.1)


@pytest.mark.parametrize(
    "text, match",
    [
        ('[train]\nloss_balance = "gradnorm"\n', r"'gradnorm' is not one of 'fixed', 'grad_norm'"),
        ("[train]\nbalance_every = 0\n", r"train.balance_every must be at least 1"),
        ("[train]\ngrad_clip_quantile = 1.0\n", r"train.grad_clip_quantile must be in \[0, 1\)"),
        ("[train]\ngrad_clip_quantile = -0.1\n", r"train.grad_clip_quantile must be in \[0, 1\)"),
    ],
)
def test_impossible_settings_are_refused(tmp_path, text, match) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(PctpError, match=match) as e:
        resolve_config(p)
    assert "bad.toml" in str(e.value)
