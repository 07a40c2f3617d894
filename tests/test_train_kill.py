"""``train`` killed at any moment resumes to the files of an uninterrupted run.

Each kill is a SIGKILL of a forked child that runs ``pctp-sumo train`` (forked from this process, so a
kill costs the training it interrupts, not a fresh interpreter's imports): a chain of children, each
resumed with ``--resume`` after the previous one was killed, until one finishes on its own; then
``log.csv`` (without its wall-time column), ``last.pt`` and ``best.pt`` (every tensor and number,
without wall times and the run id) must equal those of an uninterrupted run.

``PCTP_SUMO_KILLS`` sets the number of random kills (default 20) and ``PCTP_SUMO_KILL_SEED`` their
seed, for a longer search than CI's.
"""

from __future__ import annotations

import csv
import os
import random
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch

from pctp_sumo.cli import main

KILLS = int(os.environ.get("PCTP_SUMO_KILLS", "20"))
SEED = int(os.environ.get("PCTP_SUMO_KILL_SEED", "0"))
# Per-run quantities that are not part of the curve: wall times and the run's own id.
UNSTABLE = {"time_s", "peak_mem_gib", "run_id"}
CONFIG = 'preset = "tiny"\n[train]\nepochs = 4\nsteps_per_epoch = 1\nlr = 5e-4\n'


def _child(argv: list[str], before: Callable[[], None] | None = None) -> int:
    """Fork; the child runs ``main(argv)`` (after ``before``) and exits; return its pid."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 70
        try:
            if before is not None:
                before()
            code = main(argv)
        finally:
            os._exit(code)
    return pid


def _wait(pid: int) -> int:
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


def _argv(data: Path, config: Path, out: Path) -> list[str]:
    argv = ["train", "--quiet", "--data", str(data), "--out", str(out)]
    return argv + (["--resume"] if (out / "checkpoints" / "last.pt").is_file() else ["--config", str(config)])


def _stable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _stable(v) for k, v in obj.items() if k not in UNSTABLE}
    if isinstance(obj, (list, tuple)):
        return [_stable(v) for v in obj]
    return obj


def _same(a: Any, b: Any, where: str = "") -> str | None:
    """None if equal, else where they first differ."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        ok = isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.dtype == b.dtype
        return None if ok and a.shape == b.shape and torch.equal(a, b) else where
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return f"{where} keys {sorted(a.keys() ^ b.keys())}"
        return next((d for k in a if (d := _same(a[k], b[k], f"{where}.{k}"))), None)
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{where} length {len(a)} != {len(b)}"
        return next((d for i, (x, y) in enumerate(zip(a, b)) if (d := _same(x, y, f"{where}[{i}]"))), None)
    return None if a == b or (a != a and b != b) else f"{where}: {a!r} != {b!r}"


def _log_rows(run: Path) -> list[dict[str, str]]:
    with open(run / "log.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k not in UNSTABLE} for row in csv.DictReader(f)]


def _difference(ref: Path, run: Path) -> str | None:
    if _log_rows(ref) != _log_rows(run):
        return f"log.csv: {_log_rows(ref)} != {_log_rows(run)}"
    for name in ("last.pt", "best.pt"):
        a, b = (torch.load(r / "checkpoints" / name, weights_only=True) for r in (ref, run))
        if d := _same(_stable(a), _stable(b), name):
            return d
    stray = [p.name for p in run.rglob("*") if ".tmp" in p.name]
    return f"temporary files left: {stray}" if stray else None


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, write_dataset) -> tuple[Path, Path, Path, float]:
    """(data, config, an uninterrupted run, its wall time in seconds); the feature caches are built."""
    root = tmp_path_factory.mktemp("kill")
    data = write_dataset(root / "data", {"train": 4, "val": 2})
    config = root / "c.toml"
    config.write_text(CONFIG)
    assert _wait(_child(_argv(data, config, root / "warm"))) == 0  # builds the feature caches
    t0 = time.perf_counter()
    assert _wait(_child(_argv(data, config, root / "ref"))) == 0
    best = torch.load(root / "ref" / "checkpoints" / "best.pt", weights_only=True)["epoch"]
    assert best >= 2, "the reference run must improve after its first epoch for best.pt to matter"
    return data, config, root / "ref", time.perf_counter() - t0


def test_sigkill_at_random_moments_then_resume_is_identical(reference, tmp_path: Path) -> None:
    data, config, ref, wall = reference
    rng = random.Random(SEED)
    kills: list[float] = []
    chain = 0
    while len(kills) < KILLS:
        run = tmp_path / f"run{chain}"
        chain += 1
        for _ in range(KILLS * 3):  # a chain ends when a child finishes on its own
            pid = _child(_argv(data, config, run))
            delay = rng.uniform(0.0, wall)
            time.sleep(delay)
            if os.waitpid(pid, os.WNOHANG) != (0, 0):
                break  # it finished first
            os.kill(pid, signal.SIGKILL)
            status = _wait(pid)
            if status == 0:
                break  # it finished in the instant between the check and the kill
            assert status == -signal.SIGKILL
            kills.append(round(delay, 2))
        rc = _wait(_child(_argv(data, config, run)))  # a finished run resumes as a no-op
        assert rc == 0
        assert (d := _difference(ref, run)) is None, f"after kills at {kills} s: {d}"


def _exit_after_write(number: int) -> Callable[[], None]:
    """In the child: die (as SIGKILL does: no cleanup) right after its ``number``-th checkpoint file."""

    def patch() -> None:
        from pctp_sumo.training import checkpoint

        original, count = checkpoint.atomic_write_bytes, [0]

        def write(path: Path, data: bytes) -> None:
            original(path, data)
            if path.suffix == ".pt":
                count[0] += 1
                if count[0] == number:
                    os._exit(9)

        checkpoint.atomic_write_bytes = write

    return patch


def test_kill_between_any_two_checkpoint_writes_then_resume_is_identical(reference, tmp_path: Path) -> None:
    """Every boundary between two checkpoint files (best.pt and last.pt of one epoch included)."""
    data, config, ref, _ = reference
    for number in range(1, 20):  # at most best + last per epoch; stops once a run writes fewer
        run = tmp_path / f"run{number}"
        if _wait(_child(_argv(data, config, run), _exit_after_write(number))) == 0:
            break  # fewer checkpoint writes than ``number``: every boundary was tried
        assert _wait(_child(_argv(data, config, run))) == 0
        assert (d := _difference(ref, run)) is None, f"killed after checkpoint write {number}: {d}"
    else:
        pytest.fail("the run wrote more checkpoint files than expected")
