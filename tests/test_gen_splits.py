"""Evaluation splits cut for independence: a recipe's ``[splits.<name>]`` settings (non-overlapping
windows, one focal agent, short runs from their own seed stream) and a ``dev`` split, through the real
SUMO; the train split's bytes stay those of the same recipe without them; ``pctp-sumo stats`` prints
the runs, windows and largest share of one run per split."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from pctp_sumo.cli import main
from pctp_sumo.errors import PctpError
from pctp_sumo.generation import generate
from pctp_sumo.generation.plan import plan_runs, run_seed
from pctp_sumo.generation.recipe import SplitCounts, SplitSettings, load_recipe
from pctp_sumo.sim.networks import resolve_network

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "datasets" / "tiny.toml"
OWN = """
[splits.test]
stride = 110
focal_per_window = 1
scenarios_per_run = 2

[splits.dev]
stride = 110
focal_per_window = 1
scenarios_per_run = 2
"""


def split_bytes(root: Path, split: str) -> dict[str, str]:
    """Relative path → sha256 of every file of ``split``, and its manifest rows."""
    files = {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted((root / split).rglob("*"))
        if p.is_file()
    }
    m = pd.read_parquet(root / "manifest.parquet")
    rows = m[m["split"] == split].reset_index(drop=True)
    return files | {"manifest": hashlib.sha256(rows.to_csv().encode()).hexdigest()}


@pytest.fixture(scope="module")
def pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("splits")
    mp = pytest.MonkeyPatch()
    mp.setenv("PCTP_SUMO_CACHE", str(root / "cache"))
    text = TINY.read_text().replace("test = 4", "test = 4\ndev = 4")
    (root / "own.toml").write_text(text + OWN)
    generate(TINY, root / "plain", workers=1, progress=False)
    generate(root / "own.toml", root / "own", workers=1, progress=False)
    mp.undo()
    return root / "plain", root / "own"


def test_train_bytes_do_not_change_when_evaluation_splits_get_their_own_settings(pair) -> None:
    plain, own = pair
    assert split_bytes(plain, "train") == split_bytes(own, "train")
    assert split_bytes(plain, "val") == split_bytes(own, "val")  # val kept the recipe-wide cut
    m_plain, m_own = (pd.read_parquet(p / "manifest.parquet") for p in pair)
    test_plain, test_own = (m[m["split"] == "test"] for m in (m_plain, m_own))
    assert not set(test_plain["run_seed"]) & set(test_own["run_seed"])  # no shared simulation run


def test_own_splits_have_short_runs_of_non_overlapping_windows(pair) -> None:
    m = pd.read_parquet(pair[1] / "manifest.parquet")
    for split in ("test", "dev"):
        s = m[m["split"] == split]
        assert len(s) == 4 and s["run_id"].nunique() == 2  # 2 scenarios per run
        assert s.groupby(["run_id", "window_start"]).size().eq(1).all()  # 1 focal agent per window
        gaps = s.sort_values("window_start").groupby("run_id")["window_start"].diff().dropna()
        assert (gaps >= 110).all()
    assert not set(m.loc[m["split"] == "dev", "run_seed"]) & set(m.loc[m["split"] != "dev", "run_seed"])


def test_stats_prints_the_independence_of_each_split(pair, tmp_path: Path, capsys) -> None:
    assert main(["stats", str(pair[1]), "--out", str(tmp_path / "sheet")]) == 0
    out = capsys.readouterr().out
    assert "| split | scenes | runs | windows |" in out
    assert "| test | 4 | 2 | 4 | 2.0 | 50.0 % | no (stride >= " in out
    assert "| train | 16 |" in out and "| yes (stride >= 10) |" in out
    assert "## Independence by split" in (tmp_path / "sheet" / "datasheet.md").read_text()


def test_a_recipe_without_split_settings_keeps_its_digest_and_ids() -> None:
    recipe, _ = load_recipe(TINY)
    assert recipe.split_digest("train") == recipe.split_digest("test") == recipe.digest()
    own = replace(recipe, splits={"test": SplitSettings(stride=110)}, scenarios=SplitCounts(16, 4, 4, 4))
    assert own.split_digest("train") == recipe.digest() != own.split_digest("test")
    assert own.digest() != recipe.digest()
    assert run_seed(0, "test", 0) != run_seed(0, "test", 0, stream=1)


def test_bad_split_settings_name_the_split(tmp_path: Path) -> None:
    (tmp_path / "r.toml").write_text(TINY.read_text() + "\n[splits.tset]\nstride = 110\n")
    with pytest.raises(PctpError, match="unknown split"):
        load_recipe(tmp_path / "r.toml")
    (tmp_path / "r.toml").write_text(TINY.read_text() + "\n[splits.test]\nfocal_per_window = 0\n")
    with pytest.raises(PctpError, match="splits.test"):
        load_recipe(tmp_path / "r.toml")


@pytest.mark.parametrize("recipe_path", [REPO / "datasets" / "long12s.toml", None])
def test_shipped_recipes_plan_independent_scored_splits_and_the_same_train(
    recipe_path, tmp_path: Path
) -> None:
    recipe, base = load_recipe(recipe_path)
    nets = [resolve_network(r, base) for r in recipe.networks]
    tasks, _ = plan_runs(recipe, nets, tmp_path, {})
    for split in ("val", "test", "dev"):
        mine = [t for t in tasks if t.split == split]
        w = recipe.window_for(split)
        assert {t.quota for t in mine} == {5} and len(mine) == getattr(recipe.scenarios, split) // 5
        assert w.stride >= w.history + w.future and w.focal_per_window == 1
    if recipe_path is not None:
        assert len([t for t in tasks if t.split == "test"]) >= 200
    # the same recipe without split settings or dev: the train runs and ids as before
    before = replace(recipe, splits={}, scenarios=replace(recipe.scenarios, dev=0))
    old_tasks, _ = plan_runs(before, nets, tmp_path, {})
    train = [(t.run_id, t.seed, t.quota, t.network) for t in tasks if t.split == "train"]
    assert train == [(t.run_id, t.seed, t.quota, t.network) for t in old_tasks if t.split == "train"]
    assert recipe.split_digest("train") == before.digest()


def test_scaling_counts_keeps_the_old_split_and_gives_dev_its_share() -> None:
    old = SplitCounts(400, 50, 50)
    assert old.scaled(3) == SplitCounts(1, 1, 1) and old.scaled(500) == old and old.scaled(6).dev == 0
    new = SplitCounts(400, 50, 50, 50)
    assert new.scaled(6) == SplitCounts(3, 1, 1, 1) and new.scaled(1100) == SplitCounts(800, 100, 100, 100)


@pytest.mark.parametrize(
    ("recipe_path", "digest"),
    [(REPO / "datasets" / "long12s.toml", "15e4acb9e6dfdf1c"), (None, "6ab99cafc92e8f17")],
)
def test_train_ids_keep_the_hash_they_had_before_later_settings(recipe_path, digest: str) -> None:
    # the hash in every train scenario id of the shipped recipes, as it was before [splits], dev and
    # shipped routes existed: a change here changes the train split's bytes (and breaks checkpoints'
    # link to their data)
    recipe, _ = load_recipe(recipe_path)
    assert recipe.split_digest("train") == digest


def test_a_sweep_scores_the_split_its_spec_names(tmp_path: Path) -> None:
    from pctp_sumo.sweep.spec import load_spec

    base = '[data]\npath = "d"\n'
    (tmp_path / "dev.toml").write_text('split = "dev"\n' + base)
    assert load_spec(tmp_path / "dev.toml").split == "dev"
    (tmp_path / "bad.toml").write_text('split = "tset"\n' + base)
    with pytest.raises(PctpError, match="split"):
        load_spec(tmp_path / "bad.toml")
