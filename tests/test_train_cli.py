"""``pctp-sumo train`` face: a bad input is one line on stderr and exit code 2; a good run exits 0."""

from __future__ import annotations

import torch

from pctp_sumo.cli import main


def test_cli_train_and_errors(tmp_path, capsys, write_dataset):
    data = write_dataset(tmp_path / "ds", {"train": 4, "val": 2})
    cfg = tmp_path / "one.toml"
    cfg.write_text('preset = "tiny"\n[train]\nepochs = 1\n')
    out = tmp_path / "run"
    assert main(["train", "--data", str(data), "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    assert (out / "checkpoints" / "best.pt").is_file() and (out / "log.csv").is_file()
    capsys.readouterr()
    # the same folder again without --resume
    assert main(["train", "--data", str(data), "--config", str(cfg), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pctp-sumo train: error: ") and "--resume" in err and err.count("\n") == 1
    # resume of a finished run: nothing left to do, still a clean exit
    assert main(["train", "--data", str(data), "--out", str(out), "--resume", "--quiet"]) == 0
    (tmp_path / "empty" / "train").mkdir(parents=True)
    assert main(["train", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "r2"), "--quiet"]) == 2
    assert "no scenarios" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--config", "huge", "--out", str(tmp_path / "r3")]) == 2
    assert "neither a preset" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main(["train", "--data", str(data), "--device", "cuda", "--out", str(tmp_path / "r4")]) == 2
        assert "CUDA is not available" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--device", "tpu", "--out", str(tmp_path / "r5")]) == 2
    assert "expected cpu or cuda" in capsys.readouterr().err
