import math

import pytest
from behavior_fakes import estimate, tick, writer
from py_trees.common import Status

from behaviors import keys
from behaviors.conditions.is_fabric_flat import IsFabricFlat
from behaviors.config import GuardThresholds, Hysteresis

S, F = Status.SUCCESS, Status.FAILURE


def test_crosses_both_thresholds_with_hysteresis():
    bb = writer()
    guard = IsFabricFlat(GuardThresholds().flatness)  # on at 0.95, off below 0.93
    script = [
        (0.90, F),
        (0.949, F),  # below enter
        (0.95, S),  # enter reached
        (0.94, S),  # between leave and enter: stays on
        (0.93, S),  # at leave: still on
        (0.929, F),  # below leave: off
        (0.94, F),  # between the thresholds again: stays off
        (0.951, S),
        (math.nan, F),  # a non-finite Φ never counts as flat
        (0.94, F),
    ]
    for flatness, expected in script:
        keys.write(bb, keys.ESTIMATE, estimate(flatness=flatness))
        tick(guard, bb)
        assert guard.status == expected, (flatness, guard.feedback_message)
        assert guard.feedback_message


def test_fails_without_an_estimate_and_forgets_its_state():
    bb = writer()
    guard = IsFabricFlat(Hysteresis(0.95, 0.93, above=True))
    keys.write(bb, keys.ESTIMATE, estimate(flatness=0.99))
    tick(guard, bb)
    assert guard.status == S
    keys.write(bb, keys.ESTIMATE, None)
    tick(guard, bb)
    assert guard.status == F
    assert "no" in guard.feedback_message
    keys.write(bb, keys.ESTIMATE, estimate(flatness=0.94))
    tick(guard, bb)
    assert guard.status == F


@pytest.mark.parametrize(
    ("enter", "leave", "above"), [(0.9, 0.95, True), (0.05, 0.04, False), (math.inf, 0.1, True)]
)
def test_hysteresis_rejects_thresholds_on_the_wrong_side(enter, leave, above):
    with pytest.raises(ValueError, match="leave|finite"):
        Hysteresis(enter, leave, above)


def test_leaves_after_the_set_number_of_fresh_estimates_below_the_leave_threshold():
    bb = writer()
    guard = IsFabricFlat(GuardThresholds().flatness, leave_estimates=3)
    script = [  # (Φ, estimate time, expected)
        (0.96, 0, S),
        (0.92, 1, S),  # 1 of 3 below 0.93
        (0.92, 1, S),  # the same estimate again: still 1
        (0.92, 2, S),  # 2 of 3
        (0.94, 3, S),  # back inside the band: the count restarts
        (0.92, 4, S),
        (0.91, 5, S),
        (0.90, 6, F),  # the third in a row: off
        (0.94, 7, F),  # off, so the enter threshold applies again
    ]
    for flatness, time, expected in script:
        keys.write(bb, keys.ESTIMATE, estimate(flatness=flatness, timestamp=time))
        tick(guard, bb)
        assert guard.status == expected, (flatness, time, guard.feedback_message)
    assert guard.feedback_message == "Φ=0.94 >= 0.95: fails"


@pytest.mark.parametrize("missing", [None, math.nan])
def test_a_missing_or_non_finite_flatness_leaves_at_once(missing):
    bb = writer()
    guard = IsFabricFlat(GuardThresholds().flatness, leave_estimates=3)
    keys.write(bb, keys.ESTIMATE, estimate(flatness=0.96))
    tick(guard, bb)
    assert guard.status == S
    keys.write(bb, keys.ESTIMATE, None if missing is None else estimate(flatness=missing))
    tick(guard, bb)
    assert guard.status == F


def test_refuses_a_count_below_one():
    with pytest.raises(ValueError, match="leave_estimates"):
        IsFabricFlat(GuardThresholds().flatness, leave_estimates=0)
