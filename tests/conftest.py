"""Shared fixtures. Test files take the data builders as fixtures instead of importing each other.

- ``write_scenario`` / ``write_dataset`` / ``scenario_table``: hand-made AV2-layout files
  (``av2_fixtures.py``);
- ``synthetic_batch`` / ``synthetic_scene``: a collated batch of synthetic scenes (one scene, not
  collated) for the model tests, ``tiny_model`` and ``term_gradients`` (each loss term's gradient,
  under a device and precision) for the precision and device tests (``model_fixtures.py``);
- ``tiny_recipe``: the text of ``datasets/tiny.toml``, the seconds-long generation recipe;
- ``rebuild_report_without_cache``: ``sweep SPEC --report-only`` into a report folder while the
  sweep's cell folders are moved away, as in a fresh clone.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import av2_fixtures
import model_fixtures
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def write_scenario() -> Callable[..., Path]:
    return av2_fixtures.write_scenario


@pytest.fixture(scope="session")
def write_dataset() -> Callable[..., Path]:
    return av2_fixtures.write_dataset


@pytest.fixture(scope="session")
def scenario_table() -> Callable:
    return av2_fixtures.scenario_table


@pytest.fixture(scope="session")
def synthetic_batch() -> Callable:
    return model_fixtures.synthetic_batch


@pytest.fixture(scope="session")
def synthetic_scene() -> Callable:
    return model_fixtures.synthetic_scene


@pytest.fixture(scope="session")
def tiny_model() -> Callable:
    return model_fixtures.tiny_model


@pytest.fixture(scope="session")
def term_gradients() -> Callable:
    return model_fixtures.term_gradients


@pytest.fixture(scope="session")
def tiny_recipe() -> str:
    return (REPO / "datasets" / "tiny.toml").read_text()


@pytest.fixture(scope="session")
def transform_batch() -> Callable:
    return model_fixtures.transform_batch


@pytest.fixture(scope="session")
def adam_losses() -> Callable:
    return model_fixtures.adam_losses


def _rebuild_report_without_cache(spec: Path, cells: Path, report: Path) -> int:
    """``pctp-sumo sweep SPEC --out REPORT --report-only`` with ``cells`` moved away for the call (a
    fresh clone has no sweep cache); returns the exit status."""
    from pctp_sumo.cli import main

    away = cells.with_name(cells.name + "-away")
    cells.rename(away)
    try:
        return main(["sweep", str(spec), "--out", str(report), "--report-only", "--quiet"])
    finally:
        away.rename(cells)


@pytest.fixture(scope="session")
def rebuild_report_without_cache() -> Callable[[Path, Path, Path], int]:
    return _rebuild_report_without_cache
