"""Loss values on hand-made cases."""

import math

import pytest
import torch

from pctp_sumo.config import load_dataclass
from pctp_sumo.errors import PctpError
from pctp_sumo.model import ModelConfig
from pctp_sumo.model.losses import index_mean, laplace_nll, mixture_nll, pivot_level_weights, wta_mode
from pctp_sumo.model.pivots import pivot_layout


def test_laplace_nll_value():
    loc = torch.zeros(1, 2)
    scale = torch.tensor([[1.0, 2.0]])
    y = torch.tensor([[1.0, -2.0]])
    expected = (math.log(2) + 1.0) + (math.log(4) + 1.0)
    assert math.isclose(float(laplace_nll(loc, scale, y)), expected, rel_tol=1e-6)


def test_laplace_scale_clamp_keeps_gradient():
    scale = torch.tensor([[1e-9, 1.0]], requires_grad=True)
    laplace_nll(torch.zeros(1, 2), scale, torch.zeros(1, 2)).sum().backward()
    assert scale.grad[0, 0] != 0  # straight-through clamp


@pytest.mark.parametrize("scale", [0.1, 1.0, 10.0])
def test_scale_power_one_gives_l1_location_gradient(scale):
    """β-NLL with p = 1: the location gradient is sign(μ − y) whatever the scale (plain NLL: 1/b),
    while the value is the NLL times the detached scale."""
    loc = torch.zeros(1, 2, requires_grad=True)
    b = torch.full((1, 2), scale)
    y = torch.tensor([[1.0, -2.0]])
    laplace_nll(loc, b, y, scale_power=1.0).sum().backward()
    assert torch.allclose(loc.grad, torch.tensor([[-1.0, 1.0]]))
    plain = laplace_nll(loc.detach(), b, y)
    assert math.isclose(float(laplace_nll(loc.detach(), b, y, 1.0)), scale * float(plain), rel_tol=1e-6)
    loc.grad = None
    laplace_nll(loc, b, y).sum().backward()
    assert torch.allclose(loc.grad, torch.tensor([[-1.0, 1.0]]) / scale)


@pytest.mark.parametrize("power", [-0.5, 1.5])
def test_impossible_scale_power_is_refused(power):
    with pytest.raises(PctpError) as e:
        load_dataclass(ModelConfig, {"nll_scale_power": power}, "cfg.toml", "model")
    assert "model.nll_scale_power" in str(e.value) and "cfg.toml" in str(e.value)


def test_index_mean_per_index_then_mean():
    values = torch.tensor([[1.0, 10.0], [3.0, 20.0], [100.0, 30.0]])
    mask = torch.tensor([[True, True], [True, False], [False, False]])
    # index 0: (1 + 3) / 2 = 2; index 1: 10 / 1 = 10; mean = 6
    assert float(index_mean(values, mask)) == 6.0
    assert float(index_mean(values, torch.zeros_like(mask))) == 0.0


def test_wta_sums_levels():
    # 1 agent, 2 modes; level A (1 pivot) and level B (2 pivots)
    y_a = torch.tensor([[[10.0, 0.0]]])
    y_b = torch.tensor([[[5.0, 0.0], [10.0, 0.0]]])
    a = torch.tensor([[[[10.0, 0.0]], [[13.0, 0.0]]]])  # mode 0 exact, mode 1 off by 3
    b = torch.tensor([[[[5.0, 2.0], [10.0, 2.0]], [[5.0, 0.0], [10.0, 0.0]]]])  # mode 0 off 4, mode 1 exact
    ones = [torch.ones(1, 1, dtype=torch.bool), torch.ones(1, 2, dtype=torch.bool)]
    assert wta_mode([a], [y_a], ones[:1]).tolist() == [0]
    assert wta_mode([b], [y_b], ones[1:]).tolist() == [1]
    assert wta_mode([a, b], [y_a, y_b], ones).tolist() == [1]  # 3 < 4
    # an invalid pivot is ignored
    masked = [ones[0], torch.tensor([[True, False]])]
    b2 = b.clone()
    b2[0, 0, 0] = torch.tensor([5.0, 0.0])
    assert wta_mode([a, b2], [y_a, y_b], masked).tolist() == [0]


def test_mixture_nll_value():
    loc = torch.tensor([[[0.0, 0.0], [4.0, 0.0]]])
    scale = torch.ones(1, 2, 2)
    pi = torch.zeros(1, 2)  # equal weights
    y = torch.tensor([[1.0, 0.0]])
    nll0 = 2 * math.log(2) + 1.0
    nll1 = 2 * math.log(2) + 3.0
    expected = -math.log(0.5 * math.exp(-nll0) + 0.5 * math.exp(-nll1))
    got = mixture_nll(loc, scale, pi, y, torch.tensor([True]))
    assert math.isclose(float(got), expected, rel_tol=1e-6)
    two = mixture_nll(
        loc.repeat(2, 1, 1),
        scale.repeat(2, 1, 1),
        pi.repeat(2, 1),
        y.repeat(2, 1),
        torch.tensor([True, False]),
    )
    assert math.isclose(float(two), expected, rel_tol=1e-6)  # masked agent excluded from the mean


def test_pivot_weights():
    lay = pivot_layout(60, (1, 2, 6))
    assert pivot_level_weights(lay, "paper") == (1.0, 0.5, 10 / 60)
    assert pivot_level_weights(lay, "reference") == (0.125, 0.25, 0.75)
    assert pivot_level_weights(lay, "paper", 3.0) == (3.0, 1.5, 0.5)
    assert pivot_level_weights(lay, "uniform", 2.0) == (2.0, 2.0, 2.0)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan")])
def test_pivot_loss_scale_must_be_positive(scale):
    with pytest.raises(PctpError) as e:
        load_dataclass(ModelConfig, {"pivot_loss_scale": scale}, "cfg.toml", "model")
    assert "pivot_loss_scale" in str(e.value) and "cfg.toml" in str(e.value)
