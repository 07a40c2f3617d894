import pytest

from pctp_sumo.errors import PctpError
from pctp_sumo.model.pivots import pivot_layout, scale_schedule


def test_paper_schedule_indices_and_anchors():
    lay = pivot_layout(60, (1, 2, 6))
    assert lay.intervals == (60, 30, 10)
    assert lay.level_indices(0) == (59,)
    assert lay.level_indices(1) == (29, 59)
    assert lay.level_indices(2) == (9, 19, 29, 39, 49, 59)
    anchors = lay.anchors
    assert len(anchors) == 60
    assert anchors[:10] == (-1,) * 10  # first segment governed by the origin
    assert anchors[10:20] == (0,) * 10
    assert anchors[50:] == (4,) * 10  # the endpoint pivot never anchors a segment
    assert lay.index_tensor(-1).tolist() == [9, 19, 29, 39, 49, 59]


@pytest.mark.parametrize(
    "horizon,schedule,finest",
    [(30, (1, 3), (9, 19, 29)), (40, (2, 4, 8), tuple(range(4, 40, 5))), (12, (12,), tuple(range(12)))],
)
def test_other_schedules(horizon, schedule, finest):
    lay = pivot_layout(horizon, schedule)
    assert lay.level_indices(-1) == finest
    assert all(lay.level_indices(i)[-1] == horizon - 1 for i in range(lay.num_levels))
    seg = lay.segment_length
    assert lay.anchors == tuple(t // seg - 1 for t in range(horizon))


@pytest.mark.parametrize(
    "horizon,schedule,needle",
    [
        (60, (1, 7), "7 pivots do not divide"),
        (50, (1, 2, 6), "[1, 2, 6]"),
        (60, (6, 2), "non-decreasing"),
        (60, (), "empty"),
        (60, (0, 2), "0 pivots"),
    ],
)
def test_impossible_schedules(horizon, schedule, needle):
    with pytest.raises(PctpError, match=".*") as e:
        pivot_layout(horizon, schedule)
    assert needle in str(e.value)


def test_scale_schedule_interval():
    def interval(to):
        return scale_schedule((1, 2, 6), 60, to, keep="interval")

    assert interval(30) == (1, 3)  # 1 s pivots kept, the middle level merges
    assert interval(90) == (1, 3, 9)
    assert interval(50) == (1, 2, 5)
    assert interval(60) == (1, 2, 6)
    for to in range(10, 91, 10):
        pivot_layout(to, interval(to))  # always valid at the new horizon
    with pytest.raises(PctpError):
        scale_schedule((1, 7), 60, 30, keep="interval")


@pytest.mark.parametrize("seconds", [3, 6, 9, 12])
def test_count_scaling_is_the_default_and_keeps_the_levels(seconds):
    steps = seconds * 10
    assert scale_schedule((1, 2, 6), 60, steps) == (1, 2, 6)
    layout = pivot_layout(steps, scale_schedule((1, 2, 6), 60, steps))
    assert layout.intervals == (steps, steps // 2, steps // 6)


def test_count_scaling_refuses_an_impossible_pair_in_one_line():
    assert scale_schedule((1, 2, 4, 12), 120, 120) == (1, 2, 4, 12)
    with pytest.raises(PctpError) as e:
        scale_schedule((1, 2, 4, 12), 120, 30)  # 3 s: 4 and 12 pivots do not divide 30 steps
    msg = str(e.value)
    assert "\n" not in msg and "[1, 2, 4, 12]" in msg and "4 pivots do not divide 30" in msg
