"""The gradient-balance benchmark's classification coherence: 0 where the K logits depend on the
parameters alike (their gradients cancel), 1 where they push the parameters the same way."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_grad_balance.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_grad_balance", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _softmax_minus_posterior(n: int, k: int) -> torch.Tensor:
    g = torch.randn(n, k, generator=torch.Generator().manual_seed(0))
    return g - g.mean(-1, keepdim=True)  # sums to zero per agent, as a mixture NLL's logit gradient


def test_shared_dependence_cancels(bench) -> None:
    x, w = torch.randn(5, 3), torch.randn(3, requires_grad=True)
    logits = (x @ w).unsqueeze(1) + torch.arange(4.0)  # every logit depends on w in the same way
    assert bench.logit_coherence(logits, _softmax_minus_posterior(5, 4), [w]) == pytest.approx(0.0, abs=1e-6)


def test_opposite_dependence_adds_up(bench) -> None:
    x, w = torch.randn(5, 3), torch.randn(3, requires_grad=True)
    s = x @ w
    logits = torch.stack([s, -s], 1)  # logit gradients (a, -a) push w the same way through both
    g = torch.tensor([[1.0, -1.0]]).expand(5, 2) * torch.rand(5, 1)
    assert bench.logit_coherence(logits, g, [w]) == pytest.approx(1.0, rel=1e-6)
