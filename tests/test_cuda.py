"""The CUDA path: the same model and batch give the same losses and gradients on the GPU as on the
CPU, low-precision autocast stays close to fp32 there, and ``pctp-sumo train --device cuda`` trains,
checkpoints and predicts. Skipped where torch sees no GPU (``benchmarks/gpu_check.sh`` runs them on
one)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pctp_sumo.cli import main
from pctp_sumo.training import predict
from pctp_sumo.training.checkpoint import read_log_csv
from pctp_sumo.training.tf32 import set_tf32

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")

CUDA = torch.device("cuda")
# fp32 on the GPU against the CPU: the same operations with other kernels and summation orders (TF32
# off for matmuls and cuDNN, as ``[train] tf32 = false`` sets it; PyTorch's own default has cuDNN's
# GRU on TF32, ~1e-3 per product), so after a whole forward the loss agrees to ~1e-5 and
# gradients point the same way; a device mix-up (a tensor left on the CPU, a buffer not moved) fails
# with an error, a wrong kernel by far more.
FP32_LOSS_RTOL = 1e-4
FP32_GRAD_COS = 0.999
# autocast on the GPU, as the CPU's bf16 test (tests/test_train_speed.py): 8 (bf16) or 11 (fp16)
# mantissa bits in every matmul
LOW_LOSS_RTOL = 0.02
LOW_GRAD_COS = 0.99
LOW_CLS_GRAD_COS = 0.8


@pytest.fixture(autouse=True)
def ieee_float32():
    set_tf32(False)


@pytest.fixture(scope="module")
def batch(synthetic_batch):
    return synthetic_batch(num_scenes=2, num_agents=6, num_polygons=20)


def _cosine(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.nn.functional.cosine_similarity(a, b, dim=0))


@pytest.mark.parametrize("method", ["pctp", "qcnet"])
def test_gpu_step_matches_cpu(batch, tiny_model, term_gradients, method):
    model = tiny_model(method).eval()  # eval: no dropout, so both devices run the same function
    cpu_terms, cpu_grads = term_gradients(model, batch, "cpu")
    gpu_terms, gpu_grads = term_gradients(model, batch, CUDA)
    assert set(gpu_terms) == set(cpu_terms)
    for name, value in cpu_terms.items():
        assert float(gpu_terms[name]) == pytest.approx(float(value), rel=FP32_LOSS_RTOL, abs=1e-6), name
        assert _cosine(gpu_grads[name], cpu_grads[name]) > FP32_GRAD_COS, name


@pytest.mark.parametrize("precision", ["bf16", "fp16"])
def test_gpu_autocast_stays_close_to_fp32(batch, tiny_model, term_gradients, precision):
    if precision == "bf16" and not torch.cuda.is_bf16_supported():
        pytest.skip("this GPU has no bf16")
    model = tiny_model("pctp").eval()
    ref_terms, ref_grads = term_gradients(model, batch, CUDA)
    low_terms, low_grads = term_gradients(model, batch, CUDA, precision)
    assert all(p.dtype == torch.float32 for p in model.parameters())  # master weights stay fp32
    low, ref = float(sum(low_terms.values())), float(sum(ref_terms.values()))
    assert low == pytest.approx(ref, rel=LOW_LOSS_RTOL)
    for name in ref_grads:
        bound = LOW_CLS_GRAD_COS if name == "cls" else LOW_GRAD_COS
        assert _cosine(low_grads[name], ref_grads[name]) > bound, (name, precision)


@pytest.mark.parametrize("precision", ["fp32", "bf16", "fp16"])
def test_cli_trains_and_predicts_on_gpu(tmp_path, write_dataset, precision):
    if precision == "bf16" and not torch.cuda.is_bf16_supported():
        pytest.skip("this GPU has no bf16")
    data = write_dataset(tmp_path / "ds", {"train": 4, "val": 2})
    cfg = tmp_path / "gpu.toml"
    cfg.write_text(f'preset = "tiny"\n[train]\nepochs = 2\nprecision = "{precision}"\n')
    out = tmp_path / "run"
    args = ["train", "--data", str(data), "--config", str(cfg), "--out", str(out), "--device", "cuda"]
    assert main([*args, "--quiet"]) == 0
    rows = read_log_csv(out / "log.csv")
    assert len(rows) == 2 and all(math.isfinite(float(r["train_loss"])) for r in rows)
    assert 0 < float(rows[-1]["peak_mem_gib"]) < torch.cuda.get_device_properties(0).total_memory / 2**30
    # the checkpoint predicts on either device, and both agree
    on_gpu = predict(out, split="val", device="cuda")
    on_cpu = predict(out, split="val", device="cpu")
    assert on_gpu.scenario_ids == on_cpu.scenario_ids
    np.testing.assert_allclose(on_gpu.loc, on_cpu.loc, rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(on_gpu.prob, on_cpu.prob, rtol=1e-3, atol=1e-4)
