"""Executors for run tasks: a local process pool (default) or a Ray cluster (optional extra).

libsumo holds one simulation per process, so the local pool uses ``spawn`` worker processes that each
import libsumo themselves; with one worker the runs execute in this process. Results arrive in
completion order; determinism does not depend on it, since each run's bytes depend only on its task.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterator

from pctp_sumo.errors import PctpError
from pctp_sumo.generation.job import RunTask, execute


def run_local(tasks: list[RunTask], workers: int) -> Iterator[tuple[str, int]]:
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield execute(t)
        return
    ctx = mp.get_context("spawn")
    # longest runs first, so that a few big runs do not leave a worker idle at the end
    tasks = sorted(tasks, key=lambda t: -t.quota)
    with ctx.Pool(min(workers, len(tasks)), maxtasksperchild=None) as pool:
        yield from pool.imap_unordered(execute, tasks)


def _import_ray():  # noqa: ANN202
    try:
        import ray
    except ImportError:
        raise PctpError(
            "--backend ray needs Ray, which is not installed: pip install 'pctp-sumo[ray]'"
        ) from None
    return ray


def check_backend(backend: str) -> None:
    """Fail early, with the fix in the message, on a backend that cannot run here."""
    if backend == "ray":
        _import_ray()
    elif backend != "local":
        raise PctpError(f"unknown backend {backend!r}; use local or ray")


def run_ray(tasks: list[RunTask], workers: int) -> Iterator[tuple[str, int]]:
    """Each run is one Ray task (one CPU); ``out`` must be a folder every node can write."""
    ray = _import_ray()
    if not ray.is_initialized():
        ray.init(ignore_reinit_error=True, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(execute)
    pending = [remote.remote(t) for t in tasks]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            try:
                yield ray.get(ref)
            except ray.exceptions.RayTaskError as e:
                cause = e.as_instanceof_cause()
                if isinstance(cause, PctpError):
                    raise PctpError(str(cause)) from None
                raise


def run_tasks(tasks: list[RunTask], workers: int, backend: str) -> Iterator[tuple[str, int]]:
    check_backend(backend)
    return run_local(tasks, workers) if backend == "local" else run_ray(tasks, workers)
