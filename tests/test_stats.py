"""``pctp-sumo stats``: the impossible-step validator, the datasheet, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pctp_sumo.cli import main
from pctp_sumo.scenarios.types import ObjectType, Track, TrackCategory
from pctp_sumo.stats.datasheet import collect, impossible_steps, run_stats


def _line(speed: float, n: int = 20, heading: float = 0.0) -> Track:
    t = np.arange(n)
    pos = np.stack([t * speed / 10, np.zeros(n)], axis=1)
    vel = np.tile([speed, 0.0], (n, 1))
    return Track("1", ObjectType.VEHICLE, TrackCategory.UNSCORED_TRACK, t, pos, np.full(n, heading), vel)


def test_steady_motion_is_possible() -> None:
    assert impossible_steps(_line(12.0)) == (0, 0)


def test_a_jump_beyond_speed_plus_one_metre_counts_once() -> None:
    tr = _line(5.0)
    tr.position[10:, 1] += 1.6  # 1.68 m in one step at 5 m/s: 0.5 m allowed + 1 m slack
    assert impossible_steps(tr) == (1, 0)
    tr.position[10:, 1] -= 0.7  # 1.03 m: within the 1 m slack
    assert impossible_steps(tr) == (0, 0)


def test_a_heading_swing_counts_only_while_moving() -> None:
    tr = _line(5.0)
    tr.heading[10:] = 0.5
    assert impossible_steps(tr) == (0, 1)
    slow = _line(0.5)
    slow.heading[10:] = 2.0  # a parked or waiting object may turn its box in place
    assert impossible_steps(slow) == (0, 0)


def test_steps_across_a_gap_are_not_compared() -> None:
    tr = _line(5.0)
    keep = np.r_[0:5, 12:20]
    gap = Track("1", tr.object_type, tr.category, tr.timesteps[keep], tr.position[keep].copy(),
                tr.heading[keep], tr.velocity[keep])  # fmt: skip
    gap.position[5:, 1] += 10.0
    assert impossible_steps(gap) == (0, 0)


def test_datasheet_of_a_small_dataset(tmp_path: Path, capsys: pytest.CaptureFixture, write_dataset) -> None:
    data = write_dataset(tmp_path / "data", {"train": 3, "val": 2})
    tally = run_stats(data, tmp_path / "sheet")
    assert tally.scenes == 5 and tally.tracks == [7] * 5
    assert tally.lanes == [3] * 5 and tally.crosswalks == [1] * 5
    assert tally.types["static"] == 5 and tally.static_scenes == 5
    assert tally.bad_position == 0 and tally.bad_heading == 0
    # the focal track is fully observed for 11 s: CV FDE exists at 3 and 6 s only
    assert len(tally.cv_fde[3]) == 5 and len(tally.cv_fde[6]) == 5 and not tally.cv_fde[9]
    md = (tmp_path / "sheet" / "datasheet.md").read_text()
    assert "| tracks per scene | 7.0" in md and "58 (sample scenario)" in md
    pngs = sorted(p.name for p in (tmp_path / "sheet").glob("*.png"))
    assert len(pngs) == 5 and all(f"]({p})" in md for p in pngs)
    for p in pngs:
        assert (tmp_path / "sheet" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr().out
    assert "impossible steps" in out and "0 of" in out


def test_stats_counts_a_planted_jump(tmp_path: Path, write_dataset) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = write_dataset(tmp_path / "data", {"train": 1})
    path = next((data / "train").rglob("*.parquet"))
    table = pq.read_table(path)
    x = table.column("position_x").to_numpy().copy()
    ids, ts = table.column("track_id").to_pylist(), table.column("timestep").to_pylist()
    i = next(k for k in range(len(ids)) if ids[k] == "2" and ts[k] == 30)
    x[i:][np.array(ids[i:]) == "2"] += 5.0  # track 2 jumps 5 m ahead at step 30
    table = table.set_column(table.schema.get_field_index("position_x"), "position_x", pa.array(x))
    pq.write_table(table, path)
    tally = collect(data)
    assert (tally.bad_position, tally.bad_heading, tally.bad_tracks) == (1, 0, 1)


def test_no_scenarios_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "empty" / "train").mkdir(parents=True)
    assert main(["stats", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(tmp_path / "empty") in err and "no scenarios" in err
    assert not (tmp_path / "empty" / "datasheet").exists()


@pytest.mark.parametrize("which", ["parquet", "json"])
def test_corrupt_file_is_one_line_naming_it(tmp_path: Path, capsys, which: str, write_dataset) -> None:
    data = write_dataset(tmp_path / "data", {"train": 2})
    bad = sorted((data / "train").rglob(f"*.{which}"))[1]
    bad.write_bytes(b"garbage")
    assert main(["stats", str(data), "--out", str(tmp_path / "sheet")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err
    assert not (tmp_path / "sheet").exists()


def test_motion_panels_keep_one_colour_per_type_and_count_what_is_clipped(
    tmp_path: Path, write_dataset
) -> None:
    """The fixture's static track never moves, so it has speeds but no yaw-rate samples: its colour
    must stay unused in the yaw panel rather than pass to the next type (which then read as "static
    objects turn at +-2 rad/s")."""
    import matplotlib.colors as mcolors
    import matplotlib.pyplot as plt

    from pctp_sumo.stats.datasheet import MOTION_PANELS, collect, motion_figure, type_colours

    data = write_dataset(tmp_path / "data", {"train": 3})
    t = collect(data)
    kinds = [k for k, _ in t.types.most_common()]
    assert "static" in kinds and len(datasheet_cat(t.yaw.get("static", []))) == 0
    colours = type_colours(kinds)
    fig = motion_figure(t, kinds)
    for ax, (what, _, (lo, hi)) in zip(fig.axes, MOTION_PANELS):
        drawn = {p.get_label(): mcolors.to_hex(p.get_edgecolor()) for p in ax.patches}
        assert drawn, what
        assert all(colours[k] == c for k, c in drawn.items()), what
        samples = np.concatenate([datasheet_cat(v) for v in getattr(t, what).values()])
        outside = int(((samples < lo) | (samples > hi)).sum())
        (text,) = [x.get_text() for x in ax.texts]
        assert text.startswith(f"beyond the axis: {outside:,} (")
    assert "static" not in {p.get_label() for p in fig.axes[2].patches}
    # a value beyond the axis is counted, not piled into the edge bin
    t.speed["vehicle"].append(np.array([50.0, 60.0]))
    fig2 = motion_figure(t, kinds)
    assert fig2.axes[0].texts[0].get_text().startswith(f"beyond the axis: {outside_speed(t):,} (")
    plt.close("all")


def datasheet_cat(arrays: list) -> np.ndarray:
    return np.concatenate(arrays) if len(arrays) else np.zeros(0)


def outside_speed(t) -> int:
    x = np.concatenate([datasheet_cat(v) for v in t.speed.values()])
    return int(((x < 0) | (x > 35)).sum())
