"""Pilot: does a weight average (``train.ema``) lower the per-seed spread of PCTP − QCNet-style?

One WSD run per (method, seed) with ``train.ema`` on; the averaged and the raw weights come from the
same run (the average does not change training), so each seed gives both gaps on the same agents.
Both are scored from the cool-down branch's last checkpoint on ``--split`` (focal agents,
brier-minFDE₆). Prints, per seed, each method's error with and without the average and the gap
100 (PCTP − QCNet-style) / QCNet-style, then the gaps' mean and sd over seeds and the sd ratio.

    python eval/ema_pilot.py --data DIR --runs DIR [--horizon 60] [--seeds 0 1 2] [--budget 200]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from pctp_sumo.data.cache import open_split
from pctp_sumo.metrics import compute_metrics
from pctp_sumo.training import load_run, train
from pctp_sumo.training.checkpoint import load_checkpoint
from pctp_sumo.training.predict import collect_predictions
from pctp_sumo.training.schedule import branch_dir

METRIC = "brier_minFDE_6"
STUDY_MODEL = {
    "pivot_loss_weights": "uniform",
    "pivot_loss_scale": 2.0,
    "pivot_beta": 4.0,
    "nll_scale_power": 1.0,
}


def config(method: str, args: argparse.Namespace) -> dict:
    model = {**STUDY_MODEL, "method": method}
    if method == "pctp":
        model["pivot_schedule"] = [1, 2, 6]
    train_cfg = {
        "schedule": "wsd",
        "cooldowns": [args.budget],
        "cooldown_fraction": 0.2,
        "steps_per_epoch": args.budget // 5,
        "batch_size": 4,
        "lr": 1.5e-3,
        "warmup_steps": 10,
        "threads": 1,
        "ema": args.ema,
    }
    return {"preset": args.preset, "model": model, "train": train_cfg}


def score(run: Path, data: Path, split: str, averaged: bool) -> float:
    model, info = load_run(run, which="last")  # the average, for a run trained with train.ema
    if not averaged:
        model.load_state_dict(load_checkpoint(run / "checkpoints" / "last.pt")["model"])
    scenes = open_split(data, split, info.num_history)
    with torch.no_grad():
        p = collect_predictions(model, scenes, info.horizon, batch_size=32)
    return float(compute_metrics(p.loc, p.prob, p.target, p.target_valid, ks=(6,))[METRIC])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--runs", type=Path, required=True)
    ap.add_argument("--horizon", type=int, default=60)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--budget", type=int, default=200)
    ap.add_argument("--ema", type=float, default=0.99)
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--split", default="test")
    args = ap.parse_args()
    torch.set_num_threads(1)
    values: dict[tuple[str, int, bool], float] = {}
    for seed in args.seeds:
        for method in ("pctp", "qcnet"):
            out = args.runs / f"{method}-seed{seed}"
            resume = (out / "checkpoints" / "last.pt").is_file()
            train(
                args.data,
                config(method, args),
                out,
                horizon=args.horizon,
                seed=seed,
                resume=resume,
                progress=False,
            )
            for averaged in (False, True):
                values[(method, seed, averaged)] = score(
                    branch_dir(out, args.budget), args.data, args.split, averaged
                )
    gaps = {
        averaged: np.array(
            [100 * (values[("pctp", s, averaged)] / values[("qcnet", s, averaged)] - 1) for s in args.seeds]
        )
        for averaged in (False, True)
    }
    for s_i, seed in enumerate(args.seeds):
        print(
            f"seed {seed}: raw pctp {values[('pctp', seed, False)]:.3f} "
            f"qcnet {values[('qcnet', seed, False)]:.3f} "
            f"gap {gaps[False][s_i]:+.1f} % | ema pctp {values[('pctp', seed, True)]:.3f} "
            f"qcnet {values[('qcnet', seed, True)]:.3f} gap {gaps[True][s_i]:+.1f} %"
        )
    for averaged, name in ((False, "raw"), (True, f"ema {args.ema}")):
        g = gaps[averaged]
        print(f"{name}: gap mean {g.mean():+.2f} %, sd over {len(g)} seeds {g.std(ddof=1):.2f} points")
    print(f"sd ratio ema / raw: {gaps[True].std(ddof=1) / gaps[False].std(ddof=1):.2f}")
    print(json.dumps({f"{m}-seed{s}-{'ema' if a else 'raw'}": v for (m, s, a), v in values.items()}))


if __name__ == "__main__":
    main()
