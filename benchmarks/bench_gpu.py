"""Training on one GPU: scenes/s and peak memory of ``pctp-sumo train --device cuda`` per method and
precision, and the ratios between them.

    python benchmarks/bench_gpu.py --data DIR [--preset paper] [--batch 32] [--steps 100]
        [--methods pctp qcnet] [--precisions fp32 bf16 fp16] [--horizon-steps 60] [--device cuda]

Each (method, precision) trains the same config in its own ``pctp-sumo train`` process: three epochs
of ``--steps`` optimizer steps, val after the last only, and epoch 2 is timed (epoch 1 pays CUDA's
start-up and the allocator's growth, epoch 3 carries val).
Peak memory is ``torch.cuda.max_memory_allocated`` over the run (``log.csv``'s ``peak_mem_gib``).
Prints a table and each precision's speed over fp32 and PCTP's step time over the QCNet-style
decoder's. ``--device cpu`` runs the same on the CPU (no memory column), as a smoke test.
"""

from __future__ import annotations

import argparse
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


def peak_memory_gib(run: Path) -> float:
    from pctp_sumo.training.checkpoint import read_log_csv

    value = read_log_csv(run / "log.csv")[-1].get("peak_mem_gib")
    return float(value) if value else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--methods", nargs="+", default=["pctp", "qcnet"])
    ap.add_argument("--precisions", nargs="+", default=["fp32", "bf16", "fp16"])
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=100, help="optimizer steps per epoch (epoch 2 is timed)")
    ap.add_argument("--horizon-steps", dest="horizon", type=int, default=60, help="future 0.1 s steps")
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--keep", type=Path, help="keep the runs here (default: a temporary folder)")
    args = ap.parse_args()
    results: dict[tuple[str, str], tuple[float, float]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_gpu_") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for method in args.methods:
            for precision in args.precisions:
                tag = f"{method}_{precision}"
                cfg = work / f"{tag}.toml"
                write_config(cfg, args.preset, method, args.batch, args.steps, 0, precision=precision)
                cmd = [sys.executable, "-m", "pctp_sumo.cli", "train", "--data", str(args.data)]
                cmd += ["--config", str(cfg), "--out", str(work / tag), "--horizon-steps", str(args.horizon)]
                cmd += ["--seed", "0", "--device", args.device, "--quiet"]
                done = subprocess.run(cmd, capture_output=True, text=True)
                if done.returncode != 0:
                    print(f"{tag}: failed (exit {done.returncode}): {done.stderr.strip()[-500:]}", flush=True)
                    continue
                seconds = epoch2_seconds(work / tag)
                results[(method, precision)] = (seconds, peak_memory_gib(work / tag))
                rate = args.steps * args.batch / seconds
                print(f"{tag}: {seconds / args.steps * 1e3:.1f} ms/step, {rate:.1f} scenes/s", flush=True)
    print(
        f"\n{args.preset}, batch {args.batch}, horizon {args.horizon}, "
        f"{args.steps} timed steps, {args.device}"
    )
    print(f"  {'method':8} {'precision':9} {'ms/step':>8} {'scenes/s':>9} {'peak GiB':>9} {'vs fp32':>8}")
    for (method, precision), (seconds, mem) in results.items():
        fp32 = results.get((method, "fp32"))
        ratio = f"{fp32[0] / seconds:.2f}x" if fp32 else "-"
        rate = args.steps * args.batch / seconds
        print(
            f"  {method:8} {precision:9} {seconds / args.steps * 1e3:8.1f} {rate:9.1f} {mem:9.2f} {ratio:>8}"
        )
    for precision in args.precisions:
        p, q = results.get(("pctp", precision)), results.get(("qcnet", precision))
        if p and q:
            print(f"  PCTP step time / QCNet-style, {precision}: {p[0] / q[0]:.2f}x")


if __name__ == "__main__":
    main()
