"""Thread layout of CPU training: one process with N intra-op threads against N DDP processes
(``torchrun``, gloo) of one thread each, both running ``pctp-sumo train`` itself.

    python benchmarks/bench_layout.py --data DIR [--preset small] [--batch 32] [--steps 20]
        [--procs 2] [--horizon 60] [--repeat 2] [--method pctp] [--loader-workers 1]

Each layout trains the same config (``--batch`` scenes per optimizer step in total, so the DDP
processes take ``batch // procs`` each and follow the same schedule) for three epochs of ``--steps``
optimizer steps, with val only after the last. The timed figure is epoch 2 from ``log.csv``
(``time_s``: its steps and the checkpoint write, no val): epoch 1 pays the start-up, and the third
carries val. Also timed: one process with one thread, the reference both are divided by. The layouts
run alternately ``--repeat`` times and each keeps its fastest epoch (the machine may be shared).
``--loader-workers N`` adds the threads layout with N DataLoader worker processes collating the next
batches while the model steps (``[train] num_workers``; every other layout collates in the training
process). Prints scenes/s per layout and the ratios: which layout a preset should default to.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def write_config(
    path: Path,
    preset: str,
    method: str,
    batch: int,
    steps: int,
    threads: int,
    workers: int = 0,
    precision: str | None = None,
) -> None:
    """Three epochs of ``steps`` optimizer steps, val after the last only (``precision``: the preset's
    when None)."""
    path.write_text(
        f'preset = "{preset}"\n[model]\nmethod = "{method}"\n[train]\n'
        f"batch_size = {batch}\nepochs = 3\nsteps_per_epoch = {steps}\nval_every = 100\n"
        f"threads = {threads}\nnum_workers = {workers}\n"
        + (f'precision = "{precision}"\n' if precision else "")
    )


def epoch2_seconds(run: Path) -> float:
    """Epoch 2's seconds from ``log.csv``: its steps and the checkpoint write, no start-up, no val."""
    from pctp_sumo.training.checkpoint import read_log_csv

    return float(read_log_csv(run / "log.csv")[1]["time_s"])


def run_layout(procs: int, threads: int, workers: int, args, work: Path, tag: str) -> float:
    cfg = work / f"{tag}.toml"
    write_config(cfg, args.preset, args.method, args.batch, args.steps, threads, workers)
    out = work / tag
    shutil.rmtree(out, ignore_errors=True)
    train = ["train", "--data", str(args.data), "--config", str(cfg), "--out", str(out), "--quiet"]
    train += ["--horizon", str(args.horizon), "--seed", "0"]
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    if procs == 1:
        cmd = [sys.executable, "-m", "pctp_sumo.cli", *train]
    else:
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={procs}"]
        cmd += ["-m", "pctp_sumo.cli", *train]
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    return epoch2_seconds(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--preset", default="small")
    ap.add_argument("--method", default="pctp")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=20, help="optimizer steps per epoch (epoch 2 is timed)")
    ap.add_argument(
        "--procs", type=int, default=2, help="cores to use: threads of one process, or DDP processes"
    )
    ap.add_argument("--horizon", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument(
        "--loader-workers", type=int, default=0, help="also time the threads layout with this many"
    )
    args = ap.parse_args()
    if args.batch % args.procs:
        sys.exit(f"--batch {args.batch} is not divisible by --procs {args.procs}")
    layouts = {
        "1 process x 1 thread": (1, 1, 0),
        f"1 process x {args.procs} threads": (1, args.procs, 0),
        f"{args.procs} DDP processes x 1 thread": (args.procs, 1, 0),
    }
    if args.loader_workers:
        name = f"1 process x {args.procs} threads + {args.loader_workers} loader workers"
        layouts[name] = (1, args.procs, args.loader_workers)
    best = {name: float("inf") for name in layouts}
    with tempfile.TemporaryDirectory(prefix="bench_layout_") as tmp:
        for r in range(args.repeat):
            for i, (name, (procs, threads, workers)) in enumerate(layouts.items()):
                s = run_layout(procs, threads, workers, args, Path(tmp), f"l{i}")
                best[name] = min(best[name], s)
                print(f"round {r + 1}: {name}: {s:.2f} s for {args.steps} steps", flush=True)
    print(
        f"\n{args.method} {args.preset}, batch {args.batch}, horizon {args.horizon}, "
        f"{args.steps} steps per timed epoch (fastest of {args.repeat})"
    )
    base = best["1 process x 1 thread"]
    for name, s in best.items():
        rate = args.steps * args.batch / s
        print(f"  {name:<44} {s / args.steps:.3f} s/step  {rate:6.1f} scenes/s  {base / s:.2f}x one thread")
    a, b = (best[n] for n in list(layouts)[1:3])
    faster = list(layouts)[1] if a <= b else list(layouts)[2]
    print(f"  DDP / threads speed ratio: {a / b:.2f}x  (faster: {faster})")
    if args.loader_workers:
        print(f"  loader workers / threads speed ratio: {a / best[list(layouts)[3]]:.2f}x")


if __name__ == "__main__":
    main()
