"""Training speed per preset: samples (scenes) per second of full optimizer steps on CPU, parameter
counts of PCTP and the QCNet-style baseline at the same preset, PCTP's step time relative to it, and
(with ``--against REV``) the speed-up of this tree over a git revision timed in the same run.

    python benchmarks/bench_train.py --data DIR [--presets tiny small paper] [--steps 8] [--threads 2]
    python benchmarks/bench_train.py --data DIR --presets small paper --against 51bf36d
    python benchmarks/bench_train.py --data DIR --presets small --compile   # torch.compile, this tree
    python benchmarks/bench_train.py --data DIR --presets paper --precision bf16   # override the presets'
    python benchmarks/bench_train.py --data DIR --presets paper --precision bf16 --versus-precision fp32
    python benchmarks/bench_train.py --data DIR --presets small paper --methods pctp pctp_pivot qcnet

A step is what ``pctp-sumo train`` does per batch: forward (under the preset's ``train.precision``
autocast when the revision has one; ``auto`` as this machine resolves it), the float32 loss,
backward, gradient clipping when the preset clips, AdamW. Batches are the preset's batch size of
this tree (``--batch`` overrides; the other revision gets the same size), shuffled with a fixed
seed from the train split's feature cache, so both revisions see the same scenes; the first
``--warmup`` steps are not timed.

``--against REV`` checks ``REV`` out in a temporary ``git worktree`` and times it in a subprocess
with that tree's package first on ``sys.path``; this tree is timed the same way, alternately, and
each side keeps its fastest of ``--repeat`` rounds (the machine is shared: the minimum is the least
disturbed). The speed-up is wall time per step (both use ``--threads`` intra-op threads).
``--versus-precision P`` does the same with this tree at precision ``P`` as the other side: one model
per process, as in training (two models in one process skewed the comparison: 1.4x for bf16 there,
1.0x in separate processes, at ``paper`` on an AMX CPU).

PCTP vs QCNet aims: PCTP adds < 27 % parameters over the baseline (the reference code adds ~27 %)
and takes <= 1.3x its step time. ``pctp_pivot`` is PCTP with ``pivot_context = "pivot"`` (each
per-pivot query reads the map around its own pivot); its parameters and step time are printed as
ratios to ``pctp`` (here always agent-centred context; aim <= 1.3x at ``small``) and to ``qcnet``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# benchmark names that are a method plus [model] settings
VARIANTS: dict[str, dict[str, str]] = {
    "pctp": {"method": "pctp", "pivot_context": "agent"},  # agent-centred: the ratios' reference
    "pctp_pivot": {"method": "pctp", "pivot_context": "pivot"},  # PCTP's default ("auto") at small and paper
}


def time_steps(model, batches, train, warmup: int, net=None) -> tuple[float, float]:
    """(wall, CPU) seconds per optimizer step, averaged over the timed batches; ``net`` is the module
    called for the forward (e.g. a compiled ``model``), ``model`` by default."""
    import torch

    from pctp_sumo.training.optim import param_groups

    try:  # this tree's loop: autocast forward, float32 loss
        from pctp_sumo.training.precision import autocast, to_float32
    except ImportError:  # a revision before mixed precision: plain float32

        def autocast(device, precision):  # noqa: ARG001
            return contextlib.nullcontext()

        def to_float32(x):
            return x

    net = net or model
    precision = getattr(train, "precision", "fp32")
    device = torch.device("cpu")
    opt = torch.optim.AdamW(param_groups(model, 1e-4), lr=train.lr)
    model.train()
    wall = cpu = 0.0
    for i, batch in enumerate(batches):
        t0, c0 = time.perf_counter(), time.process_time()
        with autocast(device, precision):
            pred = net(batch)
        loss, _ = model.loss(batch, to_float32(pred))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if train.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), train.grad_clip)
        opt.step()
        if i >= warmup:
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
    n = max(1, len(batches) - warmup)
    return wall / n, cpu / n


def worker(args: argparse.Namespace) -> None:
    """Time one preset's methods in this process (whatever ``pctp_sumo`` is importable) → JSON line."""
    import torch
    from torch.utils.data import DataLoader

    from pctp_sumo.data.batch import Batch
    from pctp_sumo.data.cache import open_split
    from pctp_sumo.model import build_model
    from pctp_sumo.training.config import preset

    torch.set_num_threads(args.threads)
    run = preset(args.presets[0])
    # as that tree's training does, before the first large tensor (the allocator reads THP once)
    if getattr(run.train, "keep_freed_memory", False):
        from pctp_sumo.training.memory import keep_freed_memory

        keep_freed_memory()
    if getattr(run.train, "huge_pages", False):
        from pctp_sumo.training.memory import use_huge_pages

        use_huge_pages()
    scenes = open_split(args.data, "train")
    if args.precision and hasattr(run.train, "precision"):  # a revision without it prints fp32
        run = dataclasses.replace(run, train=dataclasses.replace(run.train, precision=args.precision))
    loader = DataLoader(
        scenes,
        batch_size=args.batch,
        shuffle=True,
        generator=torch.Generator().manual_seed(0),
        collate_fn=functools.partial(Batch.collate, horizon=args.horizon),
    )
    batches: list = []
    while not args.params_only and len(batches) < args.steps + args.warmup:
        batches += list(loader)
    batches = batches[: args.steps + args.warmup]
    out = {"precision": getattr(run.train, "precision", "fp32"), "methods": {}}
    for method in args.methods:
        torch.manual_seed(0)
        cfg = dataclasses.replace(run.model, **VARIANTS.get(method, {"method": method}))
        model = build_model(cfg, num_history=scenes.num_history, horizon=args.horizon)
        n = sum(p.numel() for p in model.parameters())
        wall = cpu = math.nan
        if n and not args.params_only:
            net = None
            if args.compile:
                from pctp_sumo.training.torch_compile import compiled

                net = compiled(model, log=lambda m: print(m, file=sys.stderr))
            wall, cpu = time_steps(model, batches, run.train, args.warmup, net)
        out["methods"][method] = {"params": n, "wall": wall, "cpu": cpu}
    print("RESULT " + json.dumps(out), flush=True)


def run_worker(tree: Path, args: argparse.Namespace, name: str, batch: int, precision: str | None) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--data", str(args.data)]
    cmd += ["--presets", name, "--methods", *args.methods, "--steps", str(args.steps)]
    cmd += ["--warmup", str(args.warmup), "--batch", str(batch), "--horizon-steps", str(args.horizon)]
    cmd += ["--threads", str(args.threads)] + (["--params-only"] if args.params_only else [])
    cmd += ["--compile"] if args.compile else []
    cmd += ["--precision", precision] if precision else []
    env = {**os.environ, "PYTHONPATH": str(tree)}
    res = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
    lines = [line for line in res.stdout.splitlines() if line.startswith("RESULT ")]
    if res.returncode or not lines:
        sys.exit(f"bench_train: timing {name} in {tree} failed:\n{res.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT ") :])


def fastest(a: dict | None, b: dict) -> dict:
    if a is None:
        return b
    for m, r in b["methods"].items():
        if not r["wall"] >= a["methods"][m]["wall"]:
            a["methods"][m] = r
    return a


@contextlib.contextmanager
def worktree(rev: str):
    tmp = tempfile.mkdtemp(prefix="bench_train_")
    path = Path(tmp) / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(path), rev], check=True)
    try:
        yield path
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(path)], check=False)
        os.rmdir(tmp)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--presets", nargs="+", default=["tiny", "small", "paper"])
    ap.add_argument(
        "--methods", nargs="+", default=["pctp", "qcnet"], help=f"methods or {', '.join(VARIANTS)}"
    )
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--batch", type=int, default=None, help="scenes per step (default: the preset's)")
    ap.add_argument("--horizon-steps", dest="horizon", type=int, default=60, help="future 0.1 s steps")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--against", metavar="REV", default=None, help="git revision to time in the same run")
    ap.add_argument("--repeat", type=int, default=1, help="rounds per side with --against (fastest kept)")
    ap.add_argument("--params-only", action="store_true", help="count parameters, time nothing")
    ap.add_argument(
        "--compile", action="store_true", help="torch.compile this model (dynamic shapes); no --against"
    )
    ap.add_argument(
        "--precision",
        choices=["auto", "fp32", "bf16"],
        help="forward autocast of both trees (default: each tree's preset's; auto as this tree resolves it)",
    )
    ap.add_argument(
        "--versus-precision",
        choices=["fp32", "bf16"],
        help="also time this tree at this precision, in its own processes alternately; no --against",
    )
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args)

    import torch

    from pctp_sumo.training.config import preset
    from pctp_sumo.training.precision import resolve_precision

    tmp = None
    if args.data is None:
        sys.path.insert(0, str(ROOT / "tests"))
        from av2_fixtures import write_dataset

        tmp = tempfile.TemporaryDirectory()
        args.data = write_dataset(Path(tmp.name), {"train": 64})
        print("no --data: timing the hand-made test scenarios")
    args.data = args.data.resolve()
    rev = None
    if args.compile and args.against:
        sys.exit("bench_train: --compile times this tree only; leave out --against")
    if args.versus_precision and args.against:
        sys.exit("bench_train: --versus-precision compares this tree with itself; leave out --against")
    if args.against:
        rev = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", args.against], capture_output=True, text=True
        ).stdout.strip() or sys.exit(f"bench_train: --against {args.against}: not a git revision")
    print(f"train scenes from {args.data}; horizon {args.horizon}; {args.threads} threads")
    print(
        f"{'preset':7s} {'tree':8s} {'method':7s} {'prec':4s} {'params':>9s} {'batch':>5s} "
        f"{'wall s/step':>11s} {'CPU s/step':>10s} {'samples/s':>9s}"
    )
    other = rev or (f"@{args.versus_precision}" if args.versus_precision else None)
    with worktree(args.against) if rev else contextlib.nullcontext() as old_tree:
        for name in args.presets:
            batch = args.batch or preset(name).train.batch_size
            # "auto" is resolved here, so that a revision without it gets the same concrete precision;
            # without --precision the other revision keeps its own preset's (the defaults compared)
            mine = resolve_precision(args.precision or preset(name).train.precision, torch.device("cpu"))
            theirs = resolve_precision(args.precision, torch.device("cpu")) if args.precision else None
            sides = {"this": (ROOT, mine)} | ({rev: (old_tree, theirs)} if rev else {})
            if args.versus_precision:
                sides[other] = (ROOT, args.versus_precision)
            results: dict[str, dict | None] = {k: None for k in sides}
            for _ in range(args.repeat if other else 1):
                for side, (tree, precision) in sides.items():
                    results[side] = fastest(results[side], run_worker(tree, args, name, batch, precision))
            for side, res in results.items():
                for method, r in res["methods"].items():
                    if not r["params"]:
                        print(f"{name:7s} {side:8s} {method:7s} {'':4s} {0:9d}  (no weights: not trained)")
                        continue
                    print(
                        f"{name:7s} {side:8s} {method:7s} {res['precision']:4s} {r['params']:9d} {batch:5d} "
                        f"{r['wall']:11.3f} {r['cpu']:10.3f} {batch / r['wall']:9.1f}"
                    )
            this = results["this"]["methods"]
            if "pctp" in this and "qcnet" in this and this["qcnet"]["params"]:
                (np_, tp), (nq, tq) = [(this[m]["params"], this[m]["wall"]) for m in ("pctp", "qcnet")]
                timing = "" if args.params_only else f", step time {tp / tq:.2f}x (aim <= 1.3x)"
                print(
                    f"{name:7s} pctp/qcnet: parameters {np_ / nq:.3f}x (+{(np_ / nq - 1) * 100:.1f} %; "
                    f"reference +27 %){timing}"
                )
            if "pctp_pivot" in this:
                npv, tpv = this["pctp_pivot"]["params"], this["pctp_pivot"]["wall"]
                for base, aim in (("pctp", " (aim <= 1.3x at small)"), ("qcnet", "")):
                    if base in this and this[base]["params"]:
                        wall = tpv / this[base]["wall"]
                        cpu = this["pctp_pivot"]["cpu"] / this[base]["cpu"]
                        timing = "" if args.params_only else f", step time {wall:.2f}x (CPU {cpu:.2f}x){aim}"
                        print(
                            f"{name:7s} pctp_pivot/{base}: parameters "
                            f"{npv / this[base]['params']:.3f}x{timing}"
                        )
            if other and not args.params_only:
                for method, r in this.items():
                    o = results[other]["methods"].get(method)
                    if r["params"] and o and o["params"]:
                        print(
                            f"{name:7s} {method:7s} speed-up vs {other}: {o['wall'] / r['wall']:.2f}x "
                            f"({o['wall']:.3f} -> {r['wall']:.3f} s/step, batch {batch})"
                        )
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
