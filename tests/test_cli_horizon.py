"""``train --horizon`` counts seconds and ``--horizon-steps`` counts 0.1 s steps; both reach
``train`` as steps, and a horizon that is no whole number of steps is one argparse line, exit 2."""

from __future__ import annotations

import pytest

from pctp_sumo import cli


@pytest.mark.parametrize(
    "flag, expected",
    [(["--horizon", "6"], 60), (["--horizon", "0.5"], 5), (["--horizon-steps", "120"], 120), ([], None)],
)
def test_train_horizon_reaches_train_in_steps(monkeypatch, tmp_path, flag, expected) -> None:
    seen = {}
    monkeypatch.setattr("pctp_sumo.training.train", lambda **kw: seen.update(kw))
    monkeypatch.setattr("pctp_sumo.training.summary.run_summary", lambda *a: "")
    assert cli.main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "run"), *flag]) == 0
    assert seen["horizon"] == expected


@pytest.mark.parametrize(
    "flag",
    [
        ["--horizon", "0.05"],
        ["--horizon", "0"],
        ["--horizon", "six"],
        ["--horizon", "6", "--horizon-steps", "60"],
    ],
)
def test_a_bad_horizon_is_one_line_and_exit_2(tmp_path, capsys, flag) -> None:
    assert cli.main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "run"), *flag]) == 2
    assert "--horizon" in capsys.readouterr().err
