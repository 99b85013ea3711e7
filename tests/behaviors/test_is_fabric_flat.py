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
