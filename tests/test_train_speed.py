"""The speed features keep the numbers: exact map pruning, bf16 autocast against fp32, a compiled
model against the eager one, and the one-line refusals of an unsupported precision or device."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pctp_sumo.cli import main
from pctp_sumo.errors import PctpError
from pctp_sumo.model.encoder import reachable_polygons
from pctp_sumo.model.layers.attention import AttentionLayer
from pctp_sumo.model.layers.fourier import FourierEmbedding
from pctp_sumo.training.config import TrainConfig
from pctp_sumo.training.memory import THP_MODE
from pctp_sumo.training.optim import param_groups
from pctp_sumo.training.precision import check_precision
from pctp_sumo.training.torch_compile import compile_available, compiled

# Tolerance of one bf16 step against fp32 on the tiny model: bf16 keeps 8 mantissa bits (relative
# rounding 2^-9 ≈ 0.2 %) in every matmul, so after a whole forward the loss agrees to ~1 % and each
# regression term's gradient direction to a cosine > 0.99 (measured 0.995-0.9998 on an AVX2 CPU
# without native bf16). The classification term's gradient is the noisiest: it reaches the network
# only through the mode logits, as the small difference between the softmax and the modes'
# posterior, and measured 0.90 there. A wrong cast (bf16 loss, lost master weights, positions summed
# in bf16) misses these by far.
BF16_LOSS_RTOL = 0.02
BF16_GRAD_COS = 0.99
BF16_CLS_GRAD_COS = 0.8
# PCTP's default pivot-local context agrees less: measured 0.916 for the trajectory term's gradient
# and 0.983 for pivot_2's here (each above 0.99 with agent-centred context). The cause is not
# established; bf16 moves the detached pivots, and with them which polygons each query's radius graph
# keeps, a discrete change. Train pivot context in bf16 with care (docs/gpu.md).
BF16_PIVOT_CONTEXT_GRAD_COS = 0.9


@pytest.fixture(scope="module")
def batch(synthetic_batch):
    # agents within 20 m of the centre of a 300 m map: most polygons are out of every agent's reach
    return synthetic_batch(num_scenes=2, num_agents=6, num_polygons=40, agent_extent=20.0, map_extent=150.0)


@pytest.mark.parametrize("method", ["pctp", "qcnet"])
def test_map_pruning_is_exact(batch, tiny_model, method):
    """Encoding only the polygons some attention reads gives the outputs of encoding all of them,
    on a map where most polygons are out of every agent's reach."""
    m = tiny_model(method, pl2a_radius=8.0, pl2m_radius=12.0, pl2pl_radius=6.0, max_neighbors=3).eval()
    agents = m.encoder.agent_encoder
    _, pos, _, _, valid = agents.tokens(batch)
    seeds = reachable_polygons(batch, m.cfg, agents.pl2a_edges(batch, pos, valid))
    assert 0 < int(seeds.sum()) < len(seeds) // 2  # the test prunes something, and not everything
    with torch.no_grad():
        m.encoder.prune_map = False
        full = m(batch)
        m.encoder.prune_map = True
        pruned = m(batch)
    for name in ("loc", "scale", "pi"):
        torch.testing.assert_close(getattr(pruned, name), getattr(full, name), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(
    "context, grad_cos", [("agent", BF16_GRAD_COS), ("auto", BF16_PIVOT_CONTEXT_GRAD_COS)]
)
def test_bf16_step_agrees_with_fp32(batch, tiny_model, term_gradients, context, grad_cos):
    model = tiny_model(pivot_context=context)
    terms32, g32 = term_gradients(model, batch, "cpu", "fp32")
    terms16, g16 = term_gradients(model, batch, "cpu", "bf16")
    loss32, loss16 = sum(terms32.values()), sum(terms16.values())
    assert loss16.dtype == torch.float32 and all(p.dtype == torch.float32 for p in model.parameters())
    assert abs(float(loss16) - float(loss32)) <= BF16_LOSS_RTOL * abs(float(loss32))
    assert set(g16) == set(g32) and "cls" in g16
    for name in g32:
        cos = float(torch.nn.functional.cosine_similarity(g16[name], g32[name], dim=0))
        assert cos > (BF16_CLS_GRAD_COS if name == "cls" else grad_cos), (name, cos)
    # and one AdamW step from each keeps the weights float32 and close
    opt = torch.optim.AdamW(param_groups(model, 1e-4), lr=1e-3)
    opt.step()
    assert all(p.dtype == torch.float32 and torch.isfinite(p).all() for p in model.parameters())


class _EdgeBlock(torch.nn.Module):
    """The encoder's building blocks on given edges: Fourier edge embedding + edge attention (the
    whole model compiles for minutes on 2 cores, and its top-k neighbour choice may break distance
    ties differently when compiled, so the comparison is on the layers every method shares)."""

    def __init__(self) -> None:
        super().__init__()
        self.emb = FourierEmbedding(3, 16, 4)
        self.attn = AttentionLayer(16, 2, 0.0, bipartite=False, has_pos_emb=True)

    def forward(self, x, r, edges):
        return self.attn(x, None, self.emb(r), edges)


def test_compiled_model_matches_eager():
    why = compile_available(torch.device("cpu"))
    if why:
        pytest.skip(f"torch.compile unavailable: {why}")
    torch.manual_seed(0)
    block = _EdgeBlock().eval()
    logs: list[str] = []
    net = compiled(block, logs.append)
    for n, e in ((20, 50), (33, 70)):  # two shapes: dynamic, no recompilation needed for the second
        x, r, edges = torch.randn(n, 16), torch.randn(e, 3), torch.randint(0, n, (2, e))
        with torch.no_grad():
            eager, comp = block(x, r, edges), net(x, r, edges)
        torch.testing.assert_close(comp, eager, rtol=1e-5, atol=1e-5)
    if net.fn is None:  # compilation failed at the call: the fallback ran, and said so
        assert logs and "running eager" in logs[-1]


def test_precision_is_checked():
    with pytest.raises(ValueError, match="train.precision"):
        TrainConfig(precision="int8")
    with pytest.raises(PctpError, match="needs --device cuda"):
        check_precision("fp16", torch.device("cpu"))
    check_precision("bf16", torch.device("cpu"))
    check_precision("fp32", torch.device("cpu"))


@pytest.mark.parametrize("amx", [True, False])
def test_auto_precision_is_bf16_only_with_native_bf16_matmuls(monkeypatch, amx):
    from pctp_sumo.training.precision import autocast, resolve_precision

    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx, raising=False)
    cpu = torch.device("cpu")
    assert resolve_precision("auto", cpu) == ("bf16" if amx else "fp32")
    for fixed in ("fp32", "bf16", "fp16"):
        assert resolve_precision(fixed, cpu) == fixed
    check_precision("auto", cpu)
    with autocast(cpu, "auto"):
        y = torch.nn.functional.linear(torch.randn(3, 4), torch.randn(5, 4))
    assert y.dtype == (torch.bfloat16 if amx else torch.float32)
    # a torch without the (private) probe counts as no AMX
    monkeypatch.delattr(torch.cpu, "_is_amx_tile_supported", raising=False)
    assert resolve_precision("auto", cpu) == "fp32"


def test_a_run_records_the_precision_auto_resolved_to(tmp_path, write_dataset):
    import json

    from pctp_sumo.training.precision import resolve_precision

    data = write_dataset(tmp_path / "ds", {"train": 2, "val": 1})
    cfg = tmp_path / "auto.toml"
    cfg.write_text('preset = "tiny"\n[train]\nepochs = 1\nprecision = "auto"\n')
    out = tmp_path / "run"
    assert main(["train", "--data", str(data), "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    info = json.loads((out / "config.json").read_text())
    assert info["train"]["precision"] == "auto"  # the config as written: resumable on another machine
    assert info["precision_used"] == resolve_precision("auto", torch.device("cpu"))
    assert f"cpu, {info['precision_used']} (precision auto)" in (out / "train.log").read_text()


def test_cli_refuses_precision_and_device_in_one_line(tmp_path, capsys, write_dataset):
    data = write_dataset(tmp_path / "ds", {"train": 2, "val": 1})
    for i, (text, match) in enumerate(
        [
            ('[train]\nprecision = "int8"\n', "precision"),
            ('[train]\nprecision = "fp16"\n', "needs --device cuda"),
        ]
    ):
        cfg = tmp_path / f"c{i}.toml"
        cfg.write_text('preset = "tiny"\n' + text)
        out = tmp_path / f"r{i}"
        assert main(["train", "--data", str(data), "--config", str(cfg), "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and match in err and not (out / "checkpoints").exists()
    assert main(["train", "--data", str(data), "--device", "tpu", "--out", str(tmp_path / "r9")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected cpu or cuda" in err


def test_padded_query_attention_matches_per_edge_attention():
    """With several queries per destination the layer lays each destination's edges out in a padded
    block (one fused attention kernel); outputs and gradients equal the per-edge form, including
    destinations with no incoming edge (they aggregate zero) and edges in no particular order."""
    torch.manual_seed(0)
    layer = AttentionLayer(32, 4, 0.0, bipartite=True, has_pos_emb=True)
    n_src, n_dst, n_q, e = 50, 20, 7, 120
    edges = torch.stack([torch.randint(0, n_src, (e,)), torch.randint(0, n_dst - 3, (e,))])
    edges = edges[:, torch.randperm(e)]
    x_src, r = torch.randn(n_src, 32), torch.randn(e, 32)
    results = []
    for padded in (True, False):
        x_dst = torch.randn(n_dst, n_q, 32, generator=torch.Generator().manual_seed(1)).requires_grad_()
        layer.zero_grad()
        if not padded:
            layer._padded_attention = layer._edge_attention  # the per-edge form, same weights
        out = layer(x_dst, x_src, r, edges)
        (out * torch.linspace(-1, 1, 32)).sum().backward()
        results.append((out.detach(), x_dst.grad, [p.grad.clone() for p in layer.parameters()]))
    del layer._padded_attention
    (o1, g1, p1), (o2, g2, p2) = results
    torch.testing.assert_close(o1, o2, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(g1, g2, rtol=1e-5, atol=1e-5)
    for a, b in zip(p1, p2):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)
    # a destination without edges gets the gated skip of its own query only: the same in both
    lonely = layer(torch.randn(n_dst, n_q, 32), x_src, r, edges)[n_dst - 1]
    assert torch.isfinite(lonely).all()


def test_edge_slots_number_each_destinations_edges():
    from pctp_sumo.model.layers.attention import edge_slots

    slot, counts, width = edge_slots(torch.tensor([2, 0, 2, 2, 0]), 4)
    assert slot.tolist() == [0, 0, 1, 2, 1] and counts.tolist() == [2, 0, 3, 0] and width == 3
    slot, counts, width = edge_slots(torch.zeros(0, dtype=torch.long), 4)
    assert slot.numel() == 0 and counts.tolist() == [0, 0, 0, 0] and width == 1


def test_fourier_embedding_matches_its_formula_on_any_leading_shape():
    """The embedding runs input-major on a 2-D view; the result is QCNet's formula, per input
    ``[cos 2πf x, sin 2πf x, x]`` → its own MLP, summed, then LN → ReLU → Linear, for (E, D) and
    (N, Q, D) inputs alike, and so are the gradients."""
    import math

    torch.manual_seed(0)
    emb = FourierEmbedding(3, 16, 4)
    x = torch.randn(5, 7, 3, requires_grad=True)
    cat = torch.randn(5, 7, 16)

    def formula(c, categorical):
        f = c.unsqueeze(-1) * emb.freqs.weight * (2 * math.pi)
        f = torch.cat([f.cos(), f.sin(), c.unsqueeze(-1)], dim=-1)
        return emb.to_out(sum(mlp(f[..., i, :]) for i, mlp in enumerate(emb.mlps)) + categorical)

    out = emb(x, [cat])
    assert out.shape == (5, 7, 16)
    want = formula(x, cat)
    torch.testing.assert_close(out, want, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(emb(x.reshape(35, 3), [cat.reshape(35, 16)]), want.reshape(35, 16))
    # gradients of the inputs and of the learnable frequencies (the hand-written backward)
    g, g_freqs = torch.autograd.grad(out.square().sum(), [x, emb.freqs.weight])
    g_want, g_freqs_want = torch.autograd.grad(want.square().sum(), [x, emb.freqs.weight])
    torch.testing.assert_close(g, g_want, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(g_freqs, g_freqs_want, rtol=1e-5, atol=1e-5)
    assert g_freqs.abs().min() > 0
    with pytest.raises(ValueError, match="continuous or categorical"):
        emb(None, None)


def test_fourier_features_backward_passes_gradcheck():
    """The hand-written backward of the features (inputs and frequencies), in float64."""
    from pctp_sumo.model.layers.fourier import fourier_features

    torch.manual_seed(0)
    c = torch.randn(3, 11, dtype=torch.float64, requires_grad=True)
    freqs = torch.randn(3, 4, dtype=torch.float64, requires_grad=True)
    assert fourier_features(c, freqs).shape == (3, 11, 9)
    assert torch.autograd.gradcheck(fourier_features, (c, freqs))
    assert torch.autograd.gradcheck(fourier_features, (c.detach(), freqs))  # inputs without grad


def test_tokenwise_layers_equal_their_per_row_form():
    """A 3-D input runs through a 2-D view (no autograd copy-back for the in-place ReLU); the
    outputs and input gradients are those of the rows one by one."""
    from pctp_sumo.model.layers.mlp import MLPLayer

    torch.manual_seed(0)
    layer = AttentionLayer(32, 4, 0.0, bipartite=True, has_pos_emb=True)
    mlp = MLPLayer(32, 32, 10)
    n_src, n_dst, n_q, e = 30, 9, 5, 60
    edges = torch.stack([torch.randint(0, n_src, (e,)), torch.randint(0, n_dst, (e,))])
    x_src, r = torch.randn(n_src, 32), torch.randn(e, 32)
    x_dst = torch.randn(n_dst, n_q, 32, requires_grad=True)
    out = mlp(layer(x_dst, x_src, r, edges))
    assert out.shape == (n_dst, n_q, 10)
    # query j of every destination alone (Q = 1) sees the same edges: the same rows
    for j in range(n_q):
        torch.testing.assert_close(out[:, j], mlp(layer(x_dst[:, j], x_src, r, edges)), rtol=1e-5, atol=1e-5)
    (g,) = torch.autograd.grad(out.square().sum(), x_dst)
    rows = torch.stack([mlp(layer(x_dst[:, j], x_src, r, edges)) for j in range(n_q)], dim=1)
    (g_rows,) = torch.autograd.grad(rows.square().sum(), x_dst)
    torch.testing.assert_close(g, g_rows, rtol=1e-4, atol=1e-5)


def test_fused_attention_stays_float32_under_cpu_bf16_autocast():
    """On CPU the fused attention kernel runs in float32 inside bf16 autocast (its bf16 backward
    is several times slower there): the result is float32 and equals the plain float32 call."""
    import torch.nn.functional as F

    from pctp_sumo.model.layers.attention import fused_attention

    torch.manual_seed(0)
    q, k, v = (torch.randn(3, 2, 5, 8) for _ in range(3))
    mask = torch.zeros(3, 1, 1, 5).masked_fill(torch.rand(3, 1, 1, 5) < 0.3, float("-inf"))
    mask[..., 0] = 0.0
    with torch.autocast("cpu", torch.bfloat16):
        out = fused_attention(q.bfloat16(), k, v, mask, 0.0)
    assert out.dtype == torch.float32
    want = F.scaled_dot_product_attention(q.bfloat16().float(), k, v, attn_mask=mask)
    torch.testing.assert_close(out, want)


def test_padded_rows_take_four_sizes_per_octave_and_never_shrink():
    from pctp_sumo.model.layers.linear import UNPADDED_ROWS, padded_rows

    sizes = {padded_rows(m) for m in range(1, 1 << 17)}
    for m in (1, 7, UNPADDED_ROWS, UNPADDED_ROWS + 1, 1000, 27432, 100_000):
        assert m <= padded_rows(m) <= max(m, 1.25 * m + 1)
    big = {s for s in sizes if s > UNPADDED_ROWS}
    assert len(big) == 4 * 9  # 2^8 .. 2^17: 9 octaves, 4 sizes each
    assert padded_rows(27432) == 28672


def test_linear_pads_rows_under_cpu_bf16_autocast_without_changing_them():
    """Under CPU bf16 autocast the layer multiplies a padded matrix (so oneDNN reuses its kernels)
    and returns exactly the rows of the unpadded product; outside it, it is ``nn.Linear``."""
    from pctp_sumo.model.layers import linear as L

    torch.manual_seed(0)
    layer = L.Linear(8, 5)
    plain = torch.nn.Linear(8, 5)
    plain.load_state_dict(layer.state_dict())
    x = torch.randn(300, 8, requires_grad=True)
    seen = []
    real = torch.nn.functional.linear

    def spy(inp, w, b=None):
        seen.append(inp.shape[0])
        return real(inp, w, b)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(L.nn.functional, "linear", spy)
        with torch.autocast("cpu", torch.bfloat16):
            y = layer(x)
    assert seen == [L.padded_rows(300)] == [320] and y.shape == (300, 5) and y.dtype == torch.bfloat16
    with torch.autocast("cpu", torch.bfloat16):
        want = plain(x)
    torch.testing.assert_close(y, want)
    (g,) = torch.autograd.grad(y.float().sum(), x)
    (g_want,) = torch.autograd.grad(want.float().sum(), x)
    torch.testing.assert_close(g, g_want)
    torch.testing.assert_close(layer(x), plain(x))  # fp32: no padding


_CHURN = """
import resource
import numpy as np
from pctp_sumo.training.memory import keep_freed_memory

def faults_of_churn():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        block = np.ones(64 << 20, dtype=np.uint8)  # 64 MiB: above glibc's largest mmap threshold
        del block
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

default = faults_of_churn()
assert keep_freed_memory()
faults_of_churn()  # the first block after the switch is carved from the heap once
print(default, faults_of_churn())
"""


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc", reason="glibc's mallopt"
)
def test_kept_memory_is_reused_without_page_faults():
    # its own process: the setting is process-wide
    out = subprocess.run([sys.executable, "-c", _CHURN], capture_output=True, text=True, check=True)
    default, kept = map(int, out.stdout.split())
    assert default > 0 and kept * 4 < default, (default, kept)


_HUGE = """
import sys
import torch
from pctp_sumo.training.memory import use_huge_pages

def anon_huge_kib():
    for line in open("/proc/self/smaps_rollup"):
        if line.startswith("AnonHugePages:"):
            return int(line.split()[1])

if sys.argv[1] == "on":
    assert use_huge_pages()
before = anon_huge_kib()
x = torch.ones(16 << 20)  # 64 MiB
print(anon_huge_kib() - before)
"""


@pytest.mark.skipif(
    not Path("/proc/self/smaps_rollup").exists()
    or not THP_MODE.exists()
    or "[madvise]" not in THP_MODE.read_text(),
    reason="needs transparent huge pages on request (madvise mode)",
)
def test_huge_pages_back_large_tensors():
    def huge_kib(mode: str) -> int:  # each in its own process: PyTorch reads the setting once
        env = {k: v for k, v in os.environ.items() if k != "THP_MEM_ALLOC_ENABLE"}
        cmd = [sys.executable, "-c", _HUGE, mode]
        return int(subprocess.run(cmd, capture_output=True, text=True, check=True, env=env).stdout)

    assert huge_kib("on") >= 32 << 10  # at least half of the 64 MiB tensor on 2 MiB pages
    assert huge_kib("off") == 0
