"""Where a sweep's report goes: beside its cells by default, ``--out`` never over git-tracked files,
``--report-to`` when a committed report is to be replaced."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from pctp_sumo.cli import main
from pctp_sumo.errors import PctpError
from pctp_sumo.sweep.destination import REPORT_DIR, report_folder, tracked_files


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_out_over_tracked_files_is_refused(tmp_path: Path) -> None:
    repo = tmp_path / "repo"
    (repo / "eval" / "reports" / "smoke").mkdir(parents=True)
    (repo / "eval" / "reports" / "smoke" / "report.md").write_text("committed\n")
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    subprocess.run(["git", "-C", str(repo), "add", "eval"], check=True)
    committed = repo / "eval" / "reports" / "smoke"
    assert [Path(f).name for f in tracked_files(committed)] == ["report.md"]
    runs = tmp_path / "cells"
    assert report_folder(runs, None, None) == runs / REPORT_DIR
    with pytest.raises(PctpError, match=r"--out .*smoke: holds files tracked by git .*--report-to"):
        report_folder(runs, committed, None)
    assert report_folder(runs, None, committed) == committed
    assert report_folder(runs, repo / "eval" / "reports" / "new", None) == repo / "eval" / "reports" / "new"
    assert tracked_files(tmp_path / "elsewhere") == []


def test_out_and_report_to_together_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text('methods = ["cv"]\n[data]\npath = "d"\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "a"), "--report-to", str(tmp_path / "b")]) == 2
    assert "give --out or --report-to, not both" in capsys.readouterr().err
