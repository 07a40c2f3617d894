"""The Python side of ``benchmarks/gpu_smoke.sh``: its API preflight, its synthetic dataset, the
``paper``-size step probe, and the JSON summary.

    python benchmarks/gpu_smoke.py preflight --device cuda --out OUT/preflight.json
    python benchmarks/gpu_smoke.py fixtures --out OUT/data
    python benchmarks/gpu_smoke.py probe --device cuda --out OUT/probe.json [--preset paper]
    python benchmarks/gpu_smoke.py summary --out OUT

The dataset is the tests' hand-made AV2 layout (``tests/av2_fixtures.py``: real Parquet and map
JSON, no SUMO). The probe times ``--steps`` training steps (forward, loss, backward, AdamW) of one
model on one synthetic batch (``tests/model_fixtures.py``) in each of fp32, TF32 and bf16: ms per
step, peak memory (CUDA allocator) and host syncs per step (CUDA's sync debug mode on a GPU, the
``CountHostSyncs`` proxy on the CPU).
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]


def preflight(device: str) -> dict:
    """Every torch API the code relies on, tried on ``device``: name → 'ok' or the error."""
    import torch

    from pctp_sumo.torch_floor import TORCH_FLOOR, check_torch

    dev = torch.device(device)
    checks: dict[str, str] = {}

    def check(name, fn):
        try:
            fn()
            checks[name] = "ok"
        except Exception as e:  # the report names what failed; the smoke check goes on
            checks[name] = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"

    p = torch.nn.Parameter(torch.randn(8, device=dev))
    p.grad = torch.randn(8, device=dev)
    check("torch_floor", check_torch)
    check("device", lambda: torch.ones(1, device=dev).sum().item())
    check("grad_scaler", lambda: torch.amp.GradScaler(dev.type, enabled=dev.type == "cuda").scale(p.sum()))
    check("get_total_norm", lambda: torch.nn.utils.get_total_norm([p.grad]))
    check("clip_grads_with_norm_", lambda: torch.nn.utils.clip_grads_with_norm_([p], 1.0, torch.tensor(2.0)))
    check("fused_adamw", lambda: torch.optim.AdamW([p], fused=True).step())
    init_params = inspect.signature(torch.distributed.init_process_group).parameters
    check("init_process_group_device_id", lambda: init_params["device_id"])
    check("bf16_autocast", lambda: _autocast_matmul(dev, torch.bfloat16))
    if dev.type == "cuda":
        check("fp16_autocast", lambda: _autocast_matmul(dev, torch.float16))
        check("pin_memory", lambda: torch.ones(4).pin_memory().to(dev, non_blocking=True))
        check("sync_debug_mode", lambda: torch.cuda.set_sync_debug_mode(0))
    from pctp_sumo.training.tf32 import set_tf32, tf32_enabled

    def tf32_round_trip():
        set_tf32(True)
        on = tf32_enabled()
        set_tf32(False)
        if not on or tf32_enabled():
            raise RuntimeError("set_tf32 did not switch tf32_enabled()")

    check("tf32_setting", tf32_round_trip)
    info = {
        "torch": torch.__version__,
        "torch_floor": ".".join(map(str, TORCH_FLOOR)),
        "cuda": torch.version.cuda,
        "device": device,
        "card": torch.cuda.get_device_name(dev) if dev.type == "cuda" else "cpu",
        "bf16": bool(torch.cuda.is_bf16_supported()) if dev.type == "cuda" else True,
        "checks": checks,
    }
    return info


def _autocast_matmul(dev, dtype):
    import torch

    a = torch.randn(16, 16, device=dev)
    with torch.autocast(dev.type, dtype=dtype):
        out = a @ a
    if out.dtype != dtype:
        raise RuntimeError(f"autocast gave {out.dtype}")


def probe(device: str, preset: str, batch_size: int, agents: int, polygons: int, steps: int) -> dict:
    import dataclasses

    import torch
    from model_fixtures import synthetic_scene

    from pctp_sumo.data.batch import Batch
    from pctp_sumo.model import PRESETS, build_model
    from pctp_sumo.training.host_syncs import CountHostSyncs
    from pctp_sumo.training.loop import autocast, to_float32
    from pctp_sumo.training.tf32 import set_tf32

    dev = torch.device(device)
    scenes = [synthetic_scene(i, num_agents=agents, num_polygons=polygons) for i in range(batch_size)]
    batch = Batch.collate(scenes, horizon=60).to(dev)
    results = {}
    for mode in ("fp32", "tf32", "bf16"):
        set_tf32(mode == "tf32")
        torch.manual_seed(0)
        model = build_model(dataclasses.replace(PRESETS[preset], method="pctp"), num_history=50, horizon=60)
        model = model.to(dev).train()
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4, fused=True)
        precision = "bf16" if mode == "bf16" else "fp32"

        def step(model=model, opt=opt, precision=precision):
            with autocast(dev, precision):
                pred = model(batch)
            loss, _ = model.loss(batch, to_float32(pred))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            return loss

        step()  # warm-up: kernels, allocator
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
            torch.cuda.reset_peak_memory_stats(dev)
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        ms = (time.perf_counter() - t0) / steps * 1e3
        syncs = _syncs_per_step(step, dev, CountHostSyncs)
        peak = torch.cuda.max_memory_allocated(dev) / 2**30 if dev.type == "cuda" else None
        results[mode] = {
            "ms_per_step": round(ms, 1),
            "peak_mem_gib": None if peak is None else round(peak, 3),
            "syncs_per_step": syncs,
        }
        print(f"{preset} {mode}: {results[mode]}", flush=True)
    set_tf32(False)
    return {
        "preset": preset,
        "batch": batch_size,
        "agents": agents,
        "polygons": polygons,
        "steps": steps,
        "device": device,
        "modes": results,
    }


def _syncs_per_step(step, dev, counter_cls) -> int:
    import torch

    if dev.type != "cuda":
        with counter_cls() as c:
            step()
        return c.total
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            step()
            torch.cuda.synchronize(dev)
        finally:
            torch.cuda.set_sync_debug_mode(0)
    return sum("synchroniz" in str(w.message) for w in seen)


def summary(out: Path) -> dict:
    stages = []
    for f in sorted((out / "stages").glob("*.json")):  # NN_name.json: in the order they ran
        stages.append(json.loads(f.read_text()))
    data = {"stages": stages, "ok": all(s["status"] in ("ok", "skipped") for s in stages)}
    for name in ("preflight", "probe"):
        f = out / f"{name}.json"
        if f.is_file():
            data[name] = json.loads(f.read_text())
    timed = out / "eval_seconds.txt"
    if timed.is_file():
        data["eval_seconds"] = float(timed.read_text())
    return data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("preflight", "fixtures", "probe", "eval", "summary"))
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--agents", type=int, default=40, help="agents per synthetic scene")
    ap.add_argument("--polygons", type=int, default=120, help="map polygons per synthetic scene")
    ap.add_argument("--steps", type=int, default=10, help="timed steps per mode")
    args = ap.parse_args()
    if args.what == "eval":  # --out: the run folder; its wall time goes to eval_seconds.txt beside
        from pctp_sumo.cli import main as cli

        t0 = time.perf_counter()
        rc = cli(
            [
                "eval",
                "--run",
                str(args.out),
                "--device",
                args.device,
                "--out",
                str(args.out / "smoke_eval.csv"),
            ]
        )
        seconds = time.perf_counter() - t0
        (args.out.parent.parent / "eval_seconds.txt").write_text(f"{seconds:.2f}\n")
        print(f"eval --device {args.device}: {seconds:.2f} s (exit {rc})")
        sys.exit(rc)
    if args.what == "fixtures":
        from av2_fixtures import write_dataset

        write_dataset(args.out, {"train": 8, "val": 4})
        print(f"{args.out}: 8 train / 4 val scenes")
        return
    if args.what == "preflight":
        data = preflight(args.device)
    elif args.what == "probe":
        data = probe(args.device, args.preset, args.batch, args.agents, args.polygons, args.steps)
    else:
        data = summary(args.out)
    path = args.out if args.what != "summary" else args.out / "summary.json"
    path.write_text(json.dumps(data, indent=2) + "\n")
    print(json.dumps(data, indent=2))
    if args.what == "preflight" and any(v != "ok" for v in data["checks"].values()):
        sys.exit(1)


if __name__ == "__main__":
    main()
