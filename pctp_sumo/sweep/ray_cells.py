"""``pctp-sumo sweep SPEC --backend ray``: each unfinished cell is one Ray task, asking for the CPUs
its training uses (``train.threads``, at least 1) and one GPU when the spec's device is CUDA, so a
study spreads over a Ray cluster (``RAY_ADDRESS``, or a local instance when none is set).

The cells' folders and the dataset must be on a file system every node sees at the same path (give
``data.path`` as an absolute path: it is part of each cell's recorded settings, so it is passed as
written). A task trains (or resumes) and scores its cell as the local backend does.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from pctp_sumo.errors import PctpError
from pctp_sumo.sweep.result import CellResult
from pctp_sumo.sweep.spec import Cell, SweepSpec, cell_config


def _ray():  # noqa: ANN202
    from pctp_sumo.generation.pool import check_backend

    check_backend("ray")  # the one-line "pip install 'pctp-sumo[ray]'" when it is missing
    import ray

    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS") or None, ignore_reinit_error=True, log_to_driver=False)
    return ray


def cell_resources(spec: SweepSpec, cell: Cell) -> dict[str, float]:
    """What one cell's task asks Ray for: its own threads ([method_train] may give it others)."""
    threads = int(cell_config(spec, cell)["train"].get("threads", 0) or 0)
    return {"num_cpus": max(1, threads), "num_gpus": 1 if spec.device.startswith("cuda") else 0}


def run_cells_on_ray(
    spec: SweepSpec,
    todo: dict[str, Cell],
    runs: Path,
    data: Path,
    results: dict[str, CellResult],
    failed: dict[str, str],
    run_cell: Callable[[SweepSpec, Cell, Path, Path], CellResult],
) -> None:
    """Run ``todo`` as Ray tasks; results and failures land as the tasks end (a failed cell is listed
    and the others go on, as with the local backend). Interrupted: the running tasks are cancelled
    and resume from their last checkpoint on a rerun. ``run_cell`` (the sweep's, importable by
    every node) trains and scores one cell."""
    ray = _ray()
    task = ray.remote(max_retries=0)(run_cell)
    runs = runs.resolve()  # a worker's current folder need not be the driver's
    refs = {
        task.options(**cell_resources(spec, cell)).remote(spec, cell, runs / key, data): key
        for key, cell in todo.items()
    }
    pending = list(refs)
    n = 0
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                key, n = refs[ref], n + 1
                try:
                    results[key] = ray.get(ref)
                    msg = f"done ({results[key].train_seconds:.0f} s training)"
                except ray.exceptions.RayTaskError as e:
                    cause = getattr(e, "cause", None) or e
                    failed[key] = (
                        str(cause) if isinstance(cause, PctpError) else f"{type(cause).__name__}: {cause}"
                    )
                    msg = f"failed: {failed[key]}"
                print(f"[{n}/{len(todo)}] {key}: {msg} (ray)", flush=True)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
