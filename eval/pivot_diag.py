"""Where pivot-guided decoding loses accuracy: the finest pivots against the trajectory, and the jump
where two segments meet.

    python eval/pivot_diag.py --run RUN [--data DATA] [--split test]

For a trained PCTP run (with pivot-guided decoding, ``use_ptp``), on the focal agents of a split,
at each finest-level pivot time: the min-over-modes error of the pivots and of the trajectory, and
the best mode's (lowest final error) step length across each segment boundary against its median
step and the truth's. A segment starts at its detached pivot, so where the pivots are worse than
the trajectory, the segment has to jump back towards the truth and the step there spikes. All
positions in the agent frame, metres.
"""

from __future__ import annotations

import argparse

import numpy as np

from pctp_sumo.evaluation.run_eval import step_diagnostics
from pctp_sumo.model.pivots import pivot_layout
from pctp_sumo.training.predict import load_run, predict


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="a PCTP run folder")
    ap.add_argument("--data", default=None, help="dataset (default: the run's)")
    ap.add_argument("--split", default="test")
    args = ap.parse_args()
    _, info = load_run(args.run)
    p = predict(args.run, split=args.split, data=args.data)
    if not p.pivots:
        raise SystemExit(f"{args.run}: a {info.method} run has no pivots")
    layout = pivot_layout(info.horizon, tuple(x.shape[2] for x in p.pivots))
    idx = np.array(layout.level_indices(-1))
    ok = p.target_valid[:, idx].all(1)
    finest, target, loc = p.pivots[-1][ok], p.target[ok], p.loc[ok]
    pivot_err = np.linalg.norm(finest - target[:, None, idx], axis=-1).min(1).mean(0)
    traj_err = np.linalg.norm(loc[:, :, idx] - target[:, None, idx], axis=-1).min(1).mean(0)
    diag = step_diagnostics(loc, target, p.target_valid[ok])
    step, truth = np.array(diag["best_mode_step_m"]), np.array(diag["true_step_m"])  # into index t
    print(f"{args.run}: {ok.sum()} focal agents valid at every pivot; schedule {list(layout.schedule)}")
    print(f"{'pivot at':>9} {'pivot err':>10} {'traj err':>9} {'step after it':>14} {'truth step':>11}")
    for j, t in enumerate(idx):
        after = f"{step[t + 1]:14.2f}" if t + 1 < len(step) else f"{'-':>14}"
        truth_after = f"{truth[t + 1]:11.2f}" if t + 1 < len(step) else f"{'-':>11}"
        print(f"{(t + 1) / 10:8.1f}s {pivot_err[j]:10.2f} {traj_err[j]:9.2f} {after} {truth_after}")
    print(f"median of the per-step mean best-mode step {np.median(step):.2f} m, truth {np.median(truth):.2f}")


if __name__ == "__main__":
    main()
