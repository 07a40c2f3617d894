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
from pctp_sumo.training import balance, rng, train
from pctp_sumo.training import distributed as D
from pctp_sumo.training.balance import LossBalance, encoder_grads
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


class _RecordGru(torch.overrides.TorchFunctionMode):
    """Records, for every ``torch.gru`` call, whether autocast was on and the input's dtype."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[bool, torch.dtype]] = []

    def __torch_function__(self, func, types, args=(), kwargs=None):
        if getattr(func, "__name__", "") == "gru":
            self.calls.append((torch.is_autocast_enabled("cpu"), args[0].dtype))
        return func(*args, **(kwargs or {}))


@pytest.mark.parametrize("method", ["pctp", "qcnet"])
def test_gru_runs_in_float32_with_autocast_off_under_bf16(synthetic_batch, tiny_model, method):
    """CUDA autocast would run the GRU in fp16 whatever its dtype (cuDNN's autocast wrapper); the
    decoders leave autocast before it. CPU autocast shows the same call."""
    model = tiny_model(method).eval()
    batch = synthetic_batch(num_scenes=2, num_agents=4, num_polygons=8)
    with _RecordGru() as seen, torch.autocast("cpu", dtype=torch.bfloat16):
        model(batch)
    assert seen.calls and set(seen.calls) == {(False, torch.float32)}


def test_grad_norm_balance_measures_unscaled_norms_when_the_scaler_is_on(
    synthetic_batch, tiny_model, monkeypatch
):
    """With fp16's gradient scaler on, each term is backpropagated times the scale (2^16 here), so
    that small fp16 gradients do not underflow, and the balance's norms are the unscaled ones."""
    batch = synthetic_batch(num_scenes=2, num_agents=4, num_polygons=8)
    cpu = D.DistInfo(rank=0, world_size=1, local_rank=0, device=torch.device("cpu"))
    backpropagated: list[dict[str, float]] = []

    def spy(model, terms):
        backpropagated.append({k: float(v.detach()) for k, v in terms.items()})
        return encoder_grads(model, terms)

    monkeypatch.setattr(balance, "encoder_grads", spy)
    plain, scaled = LossBalance(), LossBalance()
    scaler = torch.amp.GradScaler("cpu", init_scale=2.0**16)
    balance.measure_balance(tiny_model("pctp").eval(), plain, batch, "fp32", cpu)
    balance.measure_balance(tiny_model("pctp").eval(), scaled, batch, "fp32", cpu, scaler=scaler)
    for k, v in backpropagated[0].items():
        assert backpropagated[1][k] == pytest.approx(v * 2.0**16, rel=1e-6), k
    assert plain.last_norms and set(scaled.last_norms) == set(plain.last_norms)
    for k, v in plain.last_norms.items():
        assert scaled.last_norms[k] == pytest.approx(v, rel=1e-5), k


@pytest.mark.parametrize("offset", [1e4, -3e4])
def test_radius_edges_do_not_depend_on_where_the_map_lies(offset):
    """The same scenes 10-30 km from the origin give the same edges: coordinates are shifted to each
    group before the distances (on a 1/4 m grid, exact in float32 there and after the shift)."""
    from pctp_sumo.model.layers.graph import radius_edges

    g = torch.Generator().manual_seed(0)
    pos = torch.randint(0, 800, (600, 2), generator=g).float() / 4  # 0-200 m, 1/4 m grid
    group = torch.randint(0, 6, (600,), generator=g)
    near = radius_edges(pos, group, pos, group, 50.0, 32, exclude_self=True)
    far = radius_edges(pos + offset, group, pos + offset, group, 50.0, 32, exclude_self=True)
    assert near.shape[1] > 1000 and torch.equal(near, far)


def test_tf32_setting_switches_matmuls_and_cudnn_together():
    from pctp_sumo.training.tf32 import set_tf32, tf32_enabled

    try:
        set_tf32(True)
        assert tf32_enabled()
        set_tf32(False)
        assert not tf32_enabled()
        rnn = getattr(torch.backends.cudnn, "rnn", None)  # torch >= 2.9: cuDNN's own setting
        assert rnn is None or rnn.fp32_precision == "ieee"
    finally:
        set_tf32(False)
    assert TRAIN_PRESETS["paper"].tf32 is False  # fp32 presets stay IEEE float32 unless asked


def test_auto_device_is_cuda_where_torch_sees_a_card_and_says_so(monkeypatch):
    from pctp_sumo.training.device import resolve_device

    assert resolve_device("cpu") == ("cpu", None) and resolve_device("cuda:1") == ("cuda:1", None)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == ("cpu", None)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda index=0: "Some Card")
    device, line = resolve_device("auto")
    assert device == "cuda" and line.startswith("device: cuda (Some Card;") and "\n" not in line


@pytest.mark.parametrize(
    "command",
    [["eval", "--run", "r"], ["viz", "s"], ["sweep", "s.toml"], ["train", "--data", "d", "--out", "o"]],
)
def test_every_model_command_takes_a_device(command):
    from pctp_sumo.cli import build_parser

    parser = build_parser()
    assert parser.parse_args([*command, "--device", "cpu"]).device == "cpu"
    assert parser.parse_args(command).device == (None if command[0] == "sweep" else "auto")


def test_loader_workers_and_pinning_default_on_cuda_only():
    from pctp_sumo.training.config import LOADER_WORKERS_CUDA, config_changes, loader_workers

    paper = TRAIN_PRESETS["paper"]
    assert loader_workers(paper, "cuda") == LOADER_WORKERS_CUDA > 0 and loader_workers(paper, "cpu") == 0
    assert loader_workers(dataclasses.replace(paper, num_workers=3), "cpu") == 3 and paper.pin_memory
    # how a run is fed is not part of what it is: a run resumes (a sweep cell is reused) under other values
    saved = RunConfig(model=PRESETS["tiny"], train=TRAIN_PRESETS["tiny"], preset="tiny")
    given = dataclasses.replace(
        saved, train=dataclasses.replace(saved.train, num_workers=2, pin_memory=False)
    )
    assert config_changes(saved, given, None) == ""
    assert "lr" in config_changes(
        saved, dataclasses.replace(saved, train=dataclasses.replace(saved.train, lr=1.0)), None
    )


@pytest.mark.parametrize(
    "error",
    [
        "torch._dynamo.exc.InvalidBackend",
        "torch._inductor.exc.InvalidCxxCompiler",
        "torch._inductor.exc.CppCompileError",
        "torch._dynamo.exc.Unsupported",
    ],
)
def test_compile_failures_fall_back_to_eager_with_one_line(monkeypatch, error):
    import importlib

    from pctp_sumo.training import torch_compile

    module_name, cls_name = error.rsplit(".", 1)
    cls = getattr(importlib.import_module(module_name), cls_name)
    exc = cls.__new__(cls)
    Exception.__init__(exc, "compilation failed here\nsecond line")

    def broken(*args, **kwargs):
        raise exc

    monkeypatch.setattr(torch_compile, "compile_available", lambda device: None)
    monkeypatch.setattr(torch, "compile", lambda module, **kw: broken)
    lines: list[str] = []
    net = torch.nn.Linear(3, 2)
    call = torch_compile.compiled(net, lines.append)
    x = torch.randn(4, 3)
    assert torch.equal(call(x), net(x)) and torch.equal(call(x), net(x))
    assert lines == [f"train.compile: {cls_name}: compilation failed here; running eager"]


# Host syncs a `tiny` training step still has (fixed loss balance, grad_clip on, one process), each
# a value-sized output: 6 radius graphs' edge lists (nonzero), the encoder's temporal edges of 4 lags,
# the map subset and the decoder's queries (boolean indexing and nonzero), the map edges' merge
# (unique), the decoder's 3 padded-attention widths, and the loss's one read-back for the log and
# the NaN stop. Group counts and sizes come from the batch (Batch.max_agents/max_polygons), each
# edge set's width is read once per forward, and clipping and its log stay on the device. That is
# PCTP with agent-centred context; its default pivot-local context adds 6: the per-pivot queries'
# map graph (its radius query and edge width) and the polygons only pivot queries read.
# Two of those 6 are scalar reads (the graph builder's group count without batch bounds, and
# whether any polygon still needs encoding); the agent-centred step has none.
SYNCS_PER_STEP = {"agent": 23, "auto": 29}
SCALAR_READS = {"agent": 0, "auto": 2}


@pytest.mark.parametrize("context", sorted(SYNCS_PER_STEP))
def test_host_syncs_per_training_step_are_counted(tmp_path, write_dataset, context):
    from pctp_sumo.training.host_syncs import CountHostSyncs

    data = write_dataset(tmp_path / "ds", {"train": 8, "val": 2})
    counts = {}
    for steps in (2, 6):  # the difference is the steps' alone (set-up and validation cancel out)
        cfg = RunConfig(
            model=dataclasses.replace(PRESETS["tiny"], pivot_context=context),
            train=dataclasses.replace(
                TRAIN_PRESETS["tiny"], epochs=1, batch_size=1, steps_per_epoch=steps, grad_clip=1.0
            ),
            preset="tiny",
        )
        with CountHostSyncs() as c:
            train(data, cfg, tmp_path / f"run{steps}", progress=False)
        counts[steps] = c.where
    per_step = counts[6].copy()
    per_step.subtract(counts[2])
    where = {k: v / 4 for k, v in per_step.items() if v}
    assert sum(where.values()) == SYNCS_PER_STEP[context], sorted(where.items(), key=lambda kv: -kv[1])
    scalar = {k: v for k, v in where.items() if k[0] in ("__float__", "__bool__", "item")}
    assert sum(scalar.values()) == SCALAR_READS[context], scalar
