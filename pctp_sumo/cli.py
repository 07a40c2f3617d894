"""``pctp-sumo``: a thin face over each stage. Every stage is usable from Python without it.

Each subcommand parses its arguments and calls one function of its stage:
generate → ``pctp_sumo.generation.generate``; stats → ``pctp_sumo.stats``;
train → ``pctp_sumo.training.train``;
eval / viz → ``pctp_sumo.evaluation``; sweep → ``pctp_sumo.sweep``. Stage modules are imported lazily so that
``pctp-sumo --help`` is instant and one stage's heavy imports (torch, libsumo) do not slow another.

A ``PctpError`` (bad input, broken file, failed tool) becomes a one-line message and exit code 2.
Ctrl-C (exit 130) and SIGTERM (exit 143, what ``kill`` and job schedulers send) stop a command the
same way: checkpoints stay, a sweep logs the time it ran, and the same command resumes.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
import typing
from pathlib import Path

from pctp_sumo import __version__
from pctp_sumo.constants import STEP_HZ
from pctp_sumo.errors import PctpError
from pctp_sumo.overrides import Override, parse_overrides, shortcut_overrides

# The shortcut flags of train and sweep, each standing for one --set (a sweep's method is its grid's).
SHORTCUTS = (
    ("epochs", int, "train.epochs", "epochs (passes over the train split)"),
    ("steps", int, "train.steps", "optimizer steps of the whole run (replaces epochs)"),
    ("lr", float, "train.lr", "peak learning rate"),
    ("batch_size", int, "train.batch_size", "scenes per optimizer step"),
    ("method", str, "model.method", "pctp, qcnet, endpoint, mlp or cv"),
)

DEVICE_HELP = "cpu, cuda (cuda:N) or auto: cuda where torch sees a card, else cpu (default: auto)"


def _cmd_generate(args: argparse.Namespace) -> None:
    from pctp_sumo.generation import generate

    generate(
        recipe_path=args.recipe,
        out=args.out,
        scenarios=args.scenarios,
        workers=args.workers,
        seed=args.seed,
        backend=args.backend,
        progress=not args.quiet,
    )


def _device(args: argparse.Namespace) -> str:
    """``--device``, with ``auto`` (the default) resolved and said in one line (by rank 0 alone)."""
    from pctp_sumo.training.device import resolve_device

    device, why = resolve_device(args.device)
    if why and os.environ.get("RANK", "0") == "0":
        print(why, file=sys.stderr)
    return device


def _overrides(args: argparse.Namespace, sweep: bool = False) -> list[Override]:
    """``--set`` in the order given, then the shortcut flags that were given (so they win). In a
    sweep, ``--method M`` makes the grid's methods ``[M]``."""
    pairs = [
        (key, getattr(args, name)) for name, _, key, _ in SHORTCUTS if key != "model.method" or not sweep
    ]
    if sweep and args.method is not None:
        pairs.append(("methods", [args.method]))
        if args.method != "pctp":  # the schedule and ablation families vary PCTP only
            pairs += [("schedules", []), ("ablations", [])]
    return parse_overrides(args.set or []) + shortcut_overrides(pairs)


def _seconds(text: str) -> int:
    """``--horizon SECONDS`` as 0.1 s steps; a value that is not a positive whole number of steps is
    an argparse error (one line, exit 2)."""
    try:
        seconds = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    steps = round(seconds * STEP_HZ)
    if steps < 1 or abs(seconds * STEP_HZ - steps) > 1e-9:
        raise argparse.ArgumentTypeError(f"{text} s is not a positive whole number of 0.1 s steps")
    return steps


def _cmd_train(args: argparse.Namespace) -> None:
    from pctp_sumo.training import train
    from pctp_sumo.training.summary import run_summary

    t0 = time.perf_counter()
    out = train(
        data=args.data,
        config=args.config,
        out=args.out,
        horizon=args.horizon_steps if args.horizon_steps is not None else args.horizon,
        device=_device(args),
        seed=args.seed,
        resume=args.resume,
        progress=not args.quiet,
        overrides=_overrides(args),
    )
    print(run_summary(out, time.perf_counter() - t0), flush=True)


def _cmd_eval(args: argparse.Namespace) -> None:
    from pctp_sumo.evaluation import evaluate_run

    overrides = parse_overrides(args.set or []) + shortcut_overrides(
        [("train.val_batch_size", args.batch_size)]
    )
    evaluate_run(
        run_dir=args.run,
        split=args.split,
        out=args.out,
        data=args.data,
        all_scored=args.all_scored,
        device=_device(args),
        overrides=overrides,
    )


def _cmd_sweep(args: argparse.Namespace) -> None:
    from pctp_sumo.sweep import run_sweep

    run_sweep(
        spec_path=args.spec,
        out=args.out,
        only_report=args.report_only,
        progress=not args.quiet,
        device=args.device,  # None: the spec's (auto by default), said by the sweep
        overrides=_overrides(args, sweep=True),
        report_to=args.report_to,
        dry_run=args.dry_run,
        backend=args.backend,
    )


def _cmd_list(args: argparse.Namespace) -> None:
    from pctp_sumo.catalog import catalog_lines

    print("\n".join(catalog_lines()))


def _cmd_viz(args: argparse.Namespace) -> None:
    from pctp_sumo.evaluation import visualize

    out = visualize(
        scenario_dir=args.scenario_dir,
        run_dir=args.run,
        out=args.out,
        all_scored=args.all_scored,
        animate=args.animate,
        fps=args.fps,
        device=_device(args) if args.run is not None else "cpu",
        pivot_context=args.pivot_context,
    )
    print(f"wrote {out}")


def _cmd_stats(args: argparse.Namespace) -> None:
    from pctp_sumo.stats.datasheet import run_stats

    run_stats(data=args.data, out=args.out, progress=not args.quiet)


def _path(text: str) -> Path:
    """A path argument; an empty one (``--out ""``) would mean the current folder, so it is refused."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty path; give a file or folder")
    return Path(text)


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (``pctp-sumo CMD: error: ...``, exit 2), like every other
    error of the tool; ``--help`` still shows the usage."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pctp-sumo", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"pctp-sumo {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("generate", help="simulate traffic with SUMO and export AV2 scenarios")
    p.add_argument(
        "--recipe",
        default=None,
        help="a shipped recipe's name (`pctp-sumo list`) or a TOML file (default: default)",
    )
    p.add_argument("--out", type=_path, required=True, help="output folder (resumes if it exists)")
    p.add_argument("--scenarios", type=int, default=None, help="total scenarios (overrides the recipe)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count)")
    p.add_argument("--seed", type=int, default=None, help="master seed (overrides the recipe)")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_generate)

    p = sub.add_parser("stats", help="datasheet of a dataset: counts, motion, maps, impossible steps")
    p.add_argument("data", type=_path, help="dataset folder in the AV2 layout")
    p.add_argument("--out", type=_path, default=None, help="datasheet folder (default: DATA/datasheet)")
    p.add_argument("--quiet", action="store_true", help="no terminal table")
    p.set_defaults(func=_cmd_stats)

    p = sub.add_parser("train", help="train a model (pctp, qcnet, endpoint, mlp, cv)")
    p.add_argument("--data", type=_path, required=True, help="dataset folder in the AV2 layout")
    p.add_argument(
        "--config",
        type=str,
        default=None,
        help="a preset name or a TOML file (default: small; with --resume: the run's)",
    )
    p.add_argument("--out", type=_path, required=True, help="run folder")
    h = p.add_mutually_exclusive_group()
    h.add_argument(
        "--horizon",
        type=_seconds,
        default=None,
        metavar="SECONDS",
        help="seconds of future to predict, whole 0.1 s steps (default: all recorded)",
    )
    h.add_argument("--horizon-steps", type=int, default=None, metavar="STEPS", help="the same in 0.1 s steps")
    p.add_argument("--device", default="auto", help=DEVICE_HELP)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the run's last checkpoint; with more --epochs/--steps, extend a finished run",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_settings(p, SHORTCUTS)
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("eval", help="evaluate a trained run")
    p.add_argument("--run", type=_path, required=True, help="run folder written by `train`")
    p.add_argument("--split", choices=("val", "test", "dev"), default="val")
    p.add_argument("--data", type=_path, default=None, help="dataset folder (default: the run's)")
    p.add_argument("--out", type=_path, default=None, help="metrics file (.csv or .parquet; JSON beside)")
    p.add_argument("--all-scored", action="store_true", help="score all scored agents, not only focal")
    p.add_argument("--device", default="auto", help=DEVICE_HELP)
    _add_settings(p, [("batch_size", int, "train.val_batch_size", "scenes per prediction batch")])
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser("sweep", help="train and evaluate a grid of horizons × methods × schedules")
    p.add_argument("spec", help="a shipped spec's name (`pctp-sumo list`) or a TOML file")
    p.add_argument(
        "--out",
        type=_path,
        default=None,
        help="report folder, not over git-tracked files (default: RUNS/report)",
    )
    p.add_argument("--report-to", type=_path, default=None, help="report folder, tracked files included")
    p.add_argument("--dry-run", action="store_true", help="list the cells and a time estimate; run nothing")
    p.add_argument(
        "--backend", choices=("local", "ray"), default="local", help="where cells run (ray: a task each)"
    )
    p.add_argument("--report-only", action="store_true", help="rebuild the report from finished cells")
    p.add_argument(
        "--device", default=None, help="cpu, cuda or auto for training and scoring (default: the spec's)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_settings(
        p,
        [
            (n, t, k, "only this method (no schedule or ablation cells unless pctp)" if n == "method" else h)
            for n, t, k, h in SHORTCUTS
        ],
    )
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("viz", help="draw a scenario (and a run's predictions) as PNG, GIF or MP4")
    p.add_argument("scenario_dir", type=_path, help="<split>/<scenario_id>/ folder")
    p.add_argument("--run", type=_path, default=None, help="run folder whose predictions to draw")
    p.add_argument(
        "--out",
        type=_path,
        default=None,
        help="PNG path, or .gif/.mp4 with --animate (default: <id>.png/.gif)",
    )
    p.add_argument("--all-scored", action="store_true", help="predictions of every scored track")
    p.add_argument("--animate", action="store_true", help="an animation over the scenario's steps")
    p.add_argument("--fps", type=int, default=10, help="animation frames per second (default 10: real time)")
    p.add_argument("--device", default="auto", help=DEVICE_HELP)
    p.add_argument(
        "--pivot-context",
        action="store_true",
        help="also draw, for the top mode, each pivot query and the polygons it attends to",
    )
    p.set_defaults(func=_cmd_viz)

    p = sub.add_parser("list", help="the presets, methods, shipped recipes and sweep specs, one line each")
    p.set_defaults(func=_cmd_list)
    return parser


def _add_settings(p: argparse.ArgumentParser, shortcuts) -> None:
    """``--set section.key=value`` (repeatable) and the shortcut flags, each one ``--set``."""
    p.add_argument(
        "--set",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="a config setting in TOML syntax, e.g. train.epochs=2 (repeatable; checked as in the TOML)",
    )
    for name, tp, key, what in shortcuts:
        p.add_argument(f"--{name.replace('_', '-')}", type=tp, default=None, help=f"{what} (= --set {key}=…)")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is, so that it unwinds like Ctrl-C: with SIGTERM's default
    action the process dies at once and no ``finally`` runs (a sweep's time would go unlogged)."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # a usage error (exit 2, one line), --help or --version (exit 0)
        return e.code if isinstance(e.code, int) else 2
    try:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread (e.g. called from a thread): keep the default
        previous = None
    try:
        args.func(args)
    except PctpError as e:
        print(f"pctp-sumo {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        how = "add --resume to the same command" if args.command == "train" else "rerun the same command"
        what, code = ("terminated", 143) if isinstance(e, Terminated) else ("interrupted", 130)
        print(f"pctp-sumo {args.command}: {what}; {how} to continue", file=sys.stderr)
        return code
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
