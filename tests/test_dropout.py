"""The CPU dropout of ``pctp_sumo.model.layers.dropout``: its drop rate per lane of the 64-bit words
it draws, independence between lanes, scaling, gradient and seeding."""

from __future__ import annotations

import math

import pytest
import torch

from pctp_sumo.model.layers.dropout import LANE_VALUES, Dropout, drop_threshold, dropout, keep_mask

N = 1 << 20  # 2^18 words of four lanes


def test_drop_probability_is_p_quantised_to_15_bits() -> None:
    assert drop_threshold(0.1) == 3277
    assert abs(drop_threshold(0.1) / LANE_VALUES - 0.1) < 1.6e-5
    assert drop_threshold(0.0) == 0


@pytest.mark.parametrize("p", [0.1, 0.5])
def test_every_lane_of_a_word_drops_at_rate_p(p: float) -> None:
    torch.manual_seed(0)
    keep = keep_mask((N,), p, torch.device("cpu"))
    assert keep.dtype == torch.float32 and set(keep.unique().tolist()) <= {0.0, 1.0}
    q = drop_threshold(p) / LANE_VALUES
    lanes = keep.view(-1, 4)  # the four 16-bit lanes of each word, the last one the word's top
    sigma = math.sqrt(q * (1 - q) / lanes.shape[0])
    for lane in range(4):
        assert abs((1 - lanes[:, lane].mean().item()) - q) < 5 * sigma, lane


def test_lanes_of_one_word_are_independent() -> None:
    torch.manual_seed(1)
    p = 0.5
    lanes = keep_mask((N,), p, torch.device("cpu")).view(-1, 4)
    both = (lanes[:, 0] * lanes[:, 1]).mean().item()  # P(both kept) = 1/4 if independent
    sigma = math.sqrt(0.25 * 0.75 / lanes.shape[0])
    assert abs(both - 0.25) < 5 * sigma


def test_kept_values_are_scaled_so_the_mean_is_kept_and_the_gradient_is_the_mask() -> None:
    torch.manual_seed(2)
    x = torch.randn(512, 257, requires_grad=True)  # odd size: the last word is part-used
    out = dropout(x, 0.1, training=True)
    scale = LANE_VALUES / (LANE_VALUES - drop_threshold(0.1))
    kept = out != 0
    torch.testing.assert_close(out[kept], x[kept] * scale, rtol=0, atol=0)
    assert 0.85 < kept.float().mean().item() < 0.95
    out.backward(torch.ones_like(out))
    torch.testing.assert_close(x.grad, kept.float() * scale, rtol=0, atol=0)
    # E[output] = x: the mean over many draws of one element's output
    y = torch.full((N,), 2.0)
    assert abs(dropout(y, 0.1, training=True).mean().item() - 2.0) < 5 * 2.0 * math.sqrt(0.1 / 0.9 / N)


def test_identity_when_not_training_or_p_zero_and_seeded_masks_repeat() -> None:
    x = torch.randn(100, 8)
    assert dropout(x, 0.1, training=False) is x
    assert dropout(x, 0.0, training=True) is x
    layer = Dropout(0.3)
    layer.eval()
    assert layer(x) is x
    layer.train()
    torch.manual_seed(3)
    a = layer(x)
    torch.manual_seed(3)
    b = layer(x)
    torch.manual_seed(4)
    c = layer(x)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert Dropout(0.3).state_dict() == {}
