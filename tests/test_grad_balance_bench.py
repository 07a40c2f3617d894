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


def test_signal_norm_by_hand(bench) -> None:
    # two batches pushing opposite ways on the second coordinate: mean <g1, g2> = 1 - 1 = 0
    g1, g2 = torch.tensor([1.0, 1.0]), torch.tensor([1.0, -1.0])
    assert bench.signal_norm(g1 + g2, 4.0, 2) == 0.0
    # two equal batches: no noise, the signal is their norm
    g = torch.tensor([2.0, 0.0])
    assert bench.signal_norm(2 * g, 8.0, 2) == pytest.approx(2.0)


def test_signal_norm_sees_through_the_noise(bench) -> None:
    signal = torch.tensor([3.0, 4.0] + [0.0] * 98)  # |E g| = 5, each batch's noise ~ 10 (norm)
    gen = torch.Generator().manual_seed(0)
    grads = [signal + torch.randn(100, generator=gen) for _ in range(400)]
    raw = sum(float(g.norm()) for g in grads) / len(grads)
    assert raw > 10  # one batch's norm is mostly its noise
    sq = sum(float(g.pow(2).sum()) for g in grads)
    assert bench.signal_norm(sum(grads), sq, len(grads)) == pytest.approx(5.0, abs=0.5)


def test_spread_names_the_extremes_and_skips_zero_terms(bench) -> None:
    ratio, hi, lo = bench.spread({"pivot_1": 2.0, "traj": 0.5, "cls": 4.0, "unused": 0.0})
    assert (ratio, hi, lo) == (8.0, "cls", "traj")


def test_measures_at_each_point_of_one_run(bench, tmp_path, write_dataset, monkeypatch, capsys) -> None:
    data = write_dataset(tmp_path / "ds", {"train": 4, "val": 1})
    cfg = tmp_path / "run.toml"
    cfg.write_text('preset = "tiny"\n[train]\nbatch_size = 2\nhorizon = 30\n')
    argv = ["bench", "--data", str(data), "--config", str(cfg), "--at", "2", "1"]
    argv += ["--measure", "2", "--val", "1"]
    monkeypatch.setattr("sys.argv", argv)
    bench.main()
    out = capsys.readouterr().out
    assert "horizon 30" in out and "batch 2" in out and "cosine over 2 steps" in out
    assert out.index("after 1 steps") < out.index("after 2 steps")
    rows = out.split("steps | largest / smallest")[1].strip().splitlines()[1:]
    assert [r.split(" | ")[0] for r in rows] == ["1", "2"]
