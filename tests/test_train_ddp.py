"""Two-process CPU training with torchrun (DDP, gloo) follows the one-process curve.

The fixture scenes all have the same agent layout, so each process's mean loss over half the batch
averages to the one-process mean over the whole batch: the curves agree to float rounding.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from pctp_sumo.training import train
from pctp_sumo.training.checkpoint import read_log_csv

# the loss balance measures each process's half batch and averages the norms over processes
BALANCED = 'loss_balance = "grad_norm"\nbalance_every = 1\ngrad_clip_quantile = 0.5\n'
TIMEOUT_S = 240


def _torchrun(cmd: list[str]) -> subprocess.CompletedProcess[str]:
    """Run torchrun in its own process group; on a timeout the whole group is killed, so that no
    rank is left behind waiting in a collective (gloo's own timeout is hours)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True
    )
    try:
        out, err = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


@pytest.mark.parametrize("train_settings", ["", BALANCED], ids=["fixed", "balanced"])
def test_two_process_torchrun_matches_one_process(tmp_path, write_dataset, train_settings):
    data = write_dataset(tmp_path / "ds", {"train": 8, "val": 4})
    cfg = tmp_path / "tiny2.toml"
    cfg.write_text('preset = "tiny"\n[train]\nepochs = 2\n' + train_settings)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--standalone"]
    cmd += ["-m", "pctp_sumo.cli", "train", "--data", str(data), "--config", str(cfg)]
    cmd += ["--out", str(tmp_path / "ddp"), "--quiet"]
    res = _torchrun(cmd)
    assert res.returncode == 0, res.stderr[-3000:]
    two = read_log_csv(tmp_path / "ddp" / "log.csv")
    one = read_log_csv(train(data, cfg, tmp_path / "one", progress=False) / "log.csv")
    assert [r["step"] for r in two] == [r["step"] for r in one] == ["2", "4"]
    for a, b in zip(one, two):
        for key in ("train_loss", "val_minFDE_6", "val_brier_minFDE_6"):
            # the balanced runs part by ~1 % in the second epoch: float rounding of the DDP reduction
            # enters the classification term's norm, whose six logits' gradients mostly cancel
            assert float(b[key]) == pytest.approx(float(a[key]), rel=2e-2 if train_settings else 1e-3), key
    if train_settings:  # the first epoch's multipliers are the whole batch's (a mean of the two
        # processes' norms instead of the norm of their mean gradient is 7 % off)
        for key in ("balance_cls", "balance_traj", "balance_pivot_1", "train_loss"):
            assert float(two[0][key]) == pytest.approx(float(one[0][key]), rel=1e-4), key
    # only rank 0 writes: one log line per epoch
    assert (tmp_path / "ddp" / "train.log").read_text().count("epoch=") == 2


def test_a_failure_on_rank_0_alone_stops_every_rank_with_one_line(tmp_path, write_dataset):
    """Rank 0 alone builds the feature caches: a broken scenario file there must stop rank 1 too
    (told through on_main's status broadcast), not leave it waiting in a collective."""
    data = write_dataset(tmp_path / "ds", {"train": 4, "val": 2})
    broken = sorted((data / "train").glob("*/scenario_*.parquet"))[0]
    broken.write_bytes(b"not parquet")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--standalone"]
    cmd += ["-m", "pctp_sumo.cli", "train", "--data", str(data), "--config", "tiny"]
    cmd += ["--out", str(tmp_path / "ddp"), "--quiet"]
    res = _torchrun(cmd)
    assert res.returncode != 0
    # one error line per rank; the two ranks write stderr at once, so their lines may run together
    prefix = "pctp-sumo train: error:"
    errors = [prefix + e.split("\n")[0] for e in res.stderr.split(prefix)[1:]]
    assert len(errors) == 2, res.stderr[-3000:]
    assert any(broken.name in line for line in errors)  # rank 0's own error names the file
    assert any("rank 0 failed while building the feature caches" in line for line in errors)
