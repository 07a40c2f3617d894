"""``pctp-sumo generate``: plan the runs of a dataset recipe, execute the missing ones, index them.

The plan is a deterministic list of runs per split (run seed from (master seed, split, run index),
networks in turn, ``scenarios_per_run`` each); splits are made by run, so overlapping windows never
leak across splits. Finished runs are skipped on a rerun (resume). If some runs yield fewer scenarios
than their quota, further runs are planned until every split has its count — again deterministically,
since the shortfall depends only on the finished runs' output.
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
import shutil
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import orjson

from pctp_sumo import __version__
from pctp_sumo.config import to_dict
from pctp_sumo.constants import DATASET_INFO_FILE, MANIFEST_FILE, MAX_WORKERS, SPLITS
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import atomic_write, is_disk_full, no_symlink
from pctp_sumo.generation.job import RunTask
from pctp_sumo.generation.mapcache import network_map
from pctp_sumo.generation.pool import check_backend, run_tasks
from pctp_sumo.generation.recipe import DatasetRecipe, load_recipe, with_overrides
from pctp_sumo.scenarios.manifest import build_manifest, shard_count
from pctp_sumo.sim.networks import NetworkRecipe, build_network, recipe_hash, resolve_network
from pctp_sumo.sim.toolchain import sumo_version

MAX_WAVES = 6


def run_seed(master: int, split: str, index: int, stream: int = 0) -> int:
    """The simulation seed of run ``index`` of ``split``; ``stream`` > 0 draws from another stream."""
    entropy = [master, SPLITS.index(split), index] + ([stream] if stream else [])
    return int(np.random.SeedSequence(entropy).generate_state(1)[0] % 2**31)


def plan_runs(
    recipe: DatasetRecipe, nets: list[NetworkRecipe], out: Path, done: dict[str, int]
) -> tuple[list[RunTask], list[str]]:
    """(tasks of the first unfinished wave, run ids of all planned runs in order).

    Wave 1 covers each split's count in runs of at most ``scenarios_per_run``, using at least one run
    per network where the count allows runs of a third of that (so small datasets still mix all
    networks, and runs stay long enough to amortise their warm-up and demand); each later wave
    covers what the finished earlier waves fell short by. A wave is planned only once the previous
    one is complete, so every quota depends only on deterministic outcomes, never on timing or
    interruptions.
    """
    tasks: list[RunTask] = []
    order: list[str] = []
    for s, split in enumerate(SPLITS):
        short = getattr(recipe.scenarios, split)
        k = 0
        for _ in range(MAX_WAVES):
            if short <= 0:
                break
            wave_pending, got = False, 0
            per_run_max = recipe.scenarios_per_run_for(split)
            min_quota = max(1, per_run_max // 3)
            runs = max(math.ceil(short / per_run_max), min(len(nets), short // min_quota))
            per_run = math.ceil(short / max(runs, 1))
            while short > 0:
                quota = min(short, per_run)
                run_id = f"{split}-{k:05d}"
                order.append(run_id)
                if run_id in done:
                    got += done[run_id]
                else:
                    wave_pending = True
                    net = nets[(k + s) % len(nets)]
                    tasks.append(
                        RunTask(
                            run_id,
                            split,
                            k,
                            net,
                            run_seed(recipe.seed, split, k, recipe.stream_for(split)),
                            quota,
                            recipe,
                            out,
                        )  # fmt: skip
                    )
                short -= quota
                k += 1
            if wave_pending:
                break
            short = getattr(recipe.scenarios, split) - sum(
                done[r] for r in order if r.startswith(f"{split}-")
            )
        else:
            if short > 0:
                raise PctpError(
                    f"{recipe.name}: {split} runs keep yielding too few scenarios; "
                    "raise the demand density or record_margin"
                )
    return tasks, order


#: What ``generate`` writes directly inside its output folder, besides the split folders.
_OWN_ENTRIES = (".staging", ".runs", ".lock", ".recipe-digest", ".write-probe")


def _check_out(out: Path, digest: str) -> None:
    for name in (*_OWN_ENTRIES, DATASET_INFO_FILE, MANIFEST_FILE, *SPLITS):
        no_symlink(out / name, f"output folder {out}:")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise PctpError(f"output folder {out} is not writable: {e.strerror}") from None
    marker = out / ".recipe-digest"
    lines = marker.read_text().split() if marker.is_file() else []
    if lines and lines[0] != digest.split()[0] and _holds_scenarios(out):
        if len(lines) > 1 and lines[1:] == digest.split()[1:]:
            raise PctpError(
                f"output folder {out} holds a dataset of this recipe with other scenario counts; a "
                "dataset cannot grow in place (its scenario ids carry the counts): use a new --out"
            )
        raise PctpError(
            f"output folder {out} holds a dataset from another recipe/seed; use a new --out or delete it"
        )
    if not lines or lines[0] != digest.split()[0]:  # new, or a failed run of another recipe left nothing
        if not lines and any(p.name in SPLITS for p in out.iterdir()):
            raise PctpError(f"output folder {out} already holds data not made by this recipe")
        atomic_write(marker, digest + "\n")


def _holds_scenarios(out: Path) -> bool:
    """Whether ``out`` holds any finished run or scenario folder (what a failed first run never leaves)."""
    runs = out / ".runs"
    if runs.is_dir() and any(runs.glob("*.parquet")):
        return True
    return any(d.is_dir() and any(d.iterdir()) for d in (out / s for s in SPLITS))


def _disk_bytes(out: Path) -> int:
    total = 0
    for root, _, files in os.walk(out):
        for f in files:
            with contextlib.suppress(OSError):
                total += os.stat(os.path.join(root, f)).st_size
    return total


def generate(
    recipe_path: str | Path | None,
    out: str | Path,
    scenarios: int | None = None,
    workers: int | None = None,
    seed: int | None = None,
    backend: str = "local",
    progress: bool = True,
) -> dict:
    """Generate (or resume) a dataset in the AV2 layout under ``out``; return the summary."""
    t_start = time.perf_counter()
    recipe, base = load_recipe(recipe_path)
    recipe = with_overrides(recipe, scenarios, seed)
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise PctpError(f"--workers must be >= 1, got {workers}")
    if workers > MAX_WORKERS:
        raise PctpError(f"--workers {workers} is beyond the limit of {MAX_WORKERS}")
    check_backend(backend)  # before anything is built or written
    nets = [resolve_network(ref, base) for ref in recipe.networks]
    for net in nets:
        network_map(build_network(net))  # a broken network fails here, before any output
    out = Path(out)
    _check_out(out, f"{recipe.digest()} {recipe.digest(counts=False)}")
    with _exclusive(out):
        try:
            return _generate_locked(recipe, nets, out, workers, backend, progress, t_start)
        except OSError as e:
            if not is_disk_full(e):
                raise
            # _generate_locked has removed the staging folders: what is left are finished runs.
            raise PctpError(
                f"output folder {out}: disk full after {_disk_bytes(out) / 1e6:.1f} MB written "
                f"({e.strerror or e}); free some space and rerun the same command to resume"
            ) from None


@contextlib.contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold ``<out>/.lock`` so that a second ``generate`` on the same folder stops with a clear error
    instead of sharing (and deleting) the first one's staging folders."""
    with open(out / ".lock", "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise PctpError(f"output folder {out} is in use by another pctp-sumo generate") from None
        yield


def _generate_locked(
    recipe: DatasetRecipe,
    nets: list[NetworkRecipe],
    out: Path,
    workers: int,
    backend: str,
    progress: bool,
    t_start: float,
) -> dict:
    runs_dir = out / ".runs"
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=recipe.scenarios.total, unit="scen", desc="generate", file=sys.stderr, dynamic_ncols=True
        )
    try:
        while True:
            done = {p.stem: shard_count(p) for p in runs_dir.glob("*.parquet")} if runs_dir.is_dir() else {}
            tasks, order = plan_runs(recipe, nets, out, done)
            if bar is not None:
                bar.n = sum(done.get(r, 0) for r in order)
                bar.refresh()
            if not tasks:
                break
            for _, n in run_tasks(tasks, workers, backend):
                if bar is not None:
                    bar.update(n)
    except BaseException:
        # runs cut short leave only their staging folders (never a scenario folder): drop them
        shutil.rmtree(out / ".staging", ignore_errors=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    shutil.rmtree(out / ".staging", ignore_errors=True)
    manifest = build_manifest(out, order)
    counts = {s: int(sum(1 for v in manifest.column("split").to_pylist() if v == s)) for s in SPLITS}
    info = {
        "name": recipe.name,
        "recipe": to_dict(recipe),
        "recipe_digest": recipe.digest(),
        "networks": {n.name: recipe_hash(n) for n in nets},
        "pctp_sumo_version": __version__,
        "sumo_version": sumo_version(),
        "scenarios": counts,
        "layout": "<split>/<scenario_id>/scenario_<scenario_id>.parquet + log_map_archive_<scenario_id>.json",
    }
    atomic_write(
        out / DATASET_INFO_FILE, orjson.dumps(info, option=orjson.OPT_INDENT_2 | orjson.OPT_SORT_KEYS)
    )
    elapsed = time.perf_counter() - t_start
    total = sum(counts.values())
    summary = {"scenarios": total, **counts, "seconds": elapsed, "disk_bytes": _disk_bytes(out)}
    if progress:
        print(
            f"pctp-sumo generate: {total} scenarios ("
            + ", ".join(f"{s} {counts[s]}" for s in SPLITS if counts[s] or s != "dev")
            + f") in {elapsed:.1f} s = {total / max(elapsed, 1e-9):.1f} scenarios/s, "
            f"{summary['disk_bytes'] / 1e6:.1f} MB on disk -> {out}",
            file=sys.stderr,
        )
    return summary
