"""A sweep's dataset is the one its spec asks for: a folder that ``generate`` made from another recipe,
seed or split sizes (e.g. a short tour run of the same recipe) is refused before any cell trains on it,
so that no report is made on other data than its spec states."""

from __future__ import annotations

import json
from pathlib import Path

from pctp_sumo.constants import DATASET_INFO_FILE, SPLITS
from pctp_sumo.errors import PctpError
from pctp_sumo.sweep.spec import SweepSpec


def _sizes(counts: dict) -> str:
    """``16/4/4 train/val/test`` (splits with no scenes left out)."""
    named = [s for s in SPLITS if counts.get(s)]
    return f"{'/'.join(str(counts[s]) for s in named)} {'/'.join(named)}"


def check_dataset(spec: SweepSpec, spec_path: Path, data: Path) -> None:
    """PctpError when ``data`` was generated from another recipe than the spec's ``data.recipe`` (with
    its ``scenarios``/``seed``) or holds other split sizes. A folder without ``dataset.json`` (not made
    by ``generate``, e.g. AV2 itself) or a spec without a recipe is not checked."""
    from pctp_sumo.generation.recipe import load_recipe, with_overrides

    info_path = data / DATASET_INFO_FILE
    if spec.data.recipe is None or not info_path.is_file():
        return
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PctpError(f"{info_path}: unreadable ({type(e).__name__})") from None
    recipe, _ = load_recipe(spec.data.recipe)
    recipe = with_overrides(recipe, spec.data.scenarios, spec.data.seed)
    want = {s: getattr(recipe.scenarios, s) for s in SPLITS}
    have = info.get("scenarios", {}) if isinstance(info, dict) else {}
    if info.get("recipe_digest") != recipe.digest() or {s: have.get(s, 0) for s in SPLITS} != want:
        raise PctpError(
            f"{spec_path}: {data} holds {_sizes(have)} scenes of recipe "
            f"{info.get('name')!r} (digest {info.get('recipe_digest')}), not the spec's {_sizes(want)} of "
            f"{recipe.name!r} (digest {recipe.digest()}); set data.path to another folder (--set "
            f"data.path=...) or delete {data} to generate it anew"
        )
