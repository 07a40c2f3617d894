"""CPU shadows of the CUDA path's faults: what would break on a GPU, shown on the CPU.

A resume restores RNG states that were saved on the CPU even when the run trains on another device
(simulated with ``meta``, which holds no data); the torch version floor is checked in one line.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import pytest
import torch

from pctp_sumo.errors import PctpError
from pctp_sumo.model import PRESETS, build_model
from pctp_sumo.torch_floor import TORCH_FLOOR, check_torch
from pctp_sumo.training import distributed as D
from pctp_sumo.training import rng, train
from pctp_sumo.training.checkpoint import LAST, load_checkpoint
from pctp_sumo.training.config import TRAIN_PRESETS, RunConfig
from pctp_sumo.training.fit import Fit
from pctp_sumo.training.optim import param_groups
from pctp_sumo.training.progress import restore_progress

ROOT = Path(__file__).resolve().parents[1]


def _cfg(**train_over) -> RunConfig:
    return RunConfig(
        model=PRESETS["tiny"],
        train=dataclasses.replace(TRAIN_PRESETS["tiny"], epochs=1, **train_over),
        preset="tiny",
    )


@pytest.fixture(scope="module")
def data(tmp_path_factory, write_dataset):
    return write_dataset(tmp_path_factory.mktemp("ds"), {"train": 4, "val": 2})


def test_resume_restores_rng_on_the_cpu_whatever_the_training_device(data, tmp_path):
    run = train(data, _cfg(), tmp_path / "run", progress=False)
    saved = load_checkpoint(run / "checkpoints" / LAST)
    model = build_model(PRESETS["tiny"], num_history=50, horizon=60)
    optimizer = torch.optim.AdamW(param_groups(model, 1e-4), lr=1e-3)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: 1.0)
    scaler = torch.amp.GradScaler("cpu", enabled=False)
    fit = Fit(model, model, optimizer, scheduler, scaler, None, None, 1, None)
    # A run on another device than the CPU: a checkpoint mapped to it holds RNG states that
    # torch.set_rng_state refuses (meta tensors have no data, as CUDA ones are not CPU bytes).
    elsewhere = D.DistInfo(rank=0, world_size=1, local_rank=0, device=torch.device("meta"))
    torch.manual_seed(12345)  # another state than the saved one
    state = restore_progress(run / "checkpoints" / LAST, fit, elsewhere)
    assert state.epoch == 1 and state.step == saved["step"]
    assert torch.equal(torch.get_rng_state(), saved["rng"][0])


def test_rng_state_that_is_not_cpu_bytes_is_refused_in_one_line():
    info = D.DistInfo(rank=0, world_size=1, local_rank=0, device=torch.device("cpu"))
    with pytest.raises(PctpError, match="RNG state must be a CPU uint8 tensor"):
        rng.set_rng_state(info, torch.get_rng_state().to("meta"))


def test_torch_floor_is_checked_in_one_line_naming_both_versions():
    check_torch()  # the installed torch passes
    with pytest.raises(PctpError) as e:
        check_torch("2.5.1+cu124")
    msg = str(e.value)
    assert "\n" not in msg and "torch 2.5.1+cu124 is installed" in msg
    assert f"torch>={TORCH_FLOOR[0]}.{TORCH_FLOOR[1]}" in msg


def test_pyproject_states_the_same_torch_floor():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (torch_dep,) = [d for d in deps if re.match(r"torch\b", d)]
    assert torch_dep == f"torch>={TORCH_FLOOR[0]}.{TORCH_FLOOR[1]}"
