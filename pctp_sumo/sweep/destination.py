"""Where a sweep writes its report: ``<runs>/report`` beside its cells by default, ``--out DIR``
when given, and never over files a git checkout tracks (a committed report) unless asked for with
``--report-to DIR``."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Final

from pctp_sumo.errors import PctpError

REPORT_DIR: Final = "report"  # the default report folder, inside the sweep's runs folder


def tracked_files(folder: Path) -> list[str]:
    """Files under ``folder`` that a git checkout tracks ([] outside a checkout or without git)."""
    start = folder if folder.is_dir() else folder.parent
    while not start.is_dir() and start != start.parent:
        start = start.parent
    if shutil.which("git") is None:
        return []
    res = subprocess.run(
        ["git", "-C", str(start), "ls-files", "--", str(folder.resolve())],
        capture_output=True,
        text=True,
        check=False,
    )
    return res.stdout.split() if res.returncode == 0 else []


def report_folder(runs: Path, out: str | Path | None, report_to: str | Path | None) -> Path:
    """The report folder for ``--out``/``--report-to`` (at most one); ``--out`` over tracked files is
    a PctpError naming one of them."""
    if out is not None and report_to is not None:
        raise PctpError("give --out or --report-to, not both")
    if report_to is not None:
        return Path(report_to)
    if out is None:
        return runs / REPORT_DIR
    out = Path(out)
    tracked = tracked_files(out)
    if tracked:
        raise PctpError(
            f"--out {out}: holds files tracked by git ({tracked[0]}, ...); a sweep does not write over "
            "them unless told to: --report-to to replace that report, or another --out"
        )
    return out
