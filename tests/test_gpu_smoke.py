"""``benchmarks/gpu_smoke.sh --device cpu``: the GPU smoke check's stages that need no GPU run here,
so that the script a lent device runs cannot go stale unnoticed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CPU_STAGES = ("preflight", "fixtures", "train_bf16", "resume", "eval", "ddp", "probe")
GPU_STAGES = ("cuda_tests", "train_fp16", "compile")


def test_gpu_smoke_runs_its_cpu_stages_and_writes_one_summary(tmp_path):
    out = tmp_path / "smoke"
    env = {
        **os.environ,
        "OUT": str(out),
        "PYTHON": sys.executable,
        "PCTP_SUMO_CACHE": str(tmp_path / "cache"),
        "OMP_NUM_THREADS": "1",
        "SMOKE_LIMIT_SCALE": os.environ.get("SMOKE_LIMIT_SCALE", "8"),  # a shared test machine
    }
    res = subprocess.run(
        ["bash", "benchmarks/gpu_smoke.sh", "--device", "cpu"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    status = {s["stage"]: s["status"] for s in summary["stages"]}
    assert {k: status.get(k) for k in CPU_STAGES} == {k: "ok" for k in CPU_STAGES}, res.stdout[-3000:]
    assert {k: status.get(k) for k in GPU_STAGES} == {k: "skipped" for k in GPU_STAGES}
    assert summary["ok"] and set(summary["preflight"]["checks"].values()) == {"ok"}
    modes = summary["probe"]["modes"]
    assert set(modes) == {"fp32", "tf32", "bf16"}
    assert all(m["ms_per_step"] > 0 and m["syncs_per_step"] > 0 for m in modes.values())
    assert summary["eval_seconds"] > 0
    assert (out / "runs" / "ddp" / "checkpoints" / "last.pt").is_file()
