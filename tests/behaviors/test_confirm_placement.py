import math

import numpy as np
import pytest
from behavior_fakes import estimate, tick, writer
from py_trees.common import Status

from behaviors import keys
from behaviors.actions.commanding_leaf import LIFT
from behaviors.actions.confirm_placement import ConfirmPlacement, placement_fault
from behaviors.config import ConvergenceConfig, GuardThresholds, Hysteresis

THRESHOLDS = GuardThresholds()  # leave tolerances: 8 mm, 0.8°, Φ 0.93
CONVERGENCE, FLATNESS = THRESHOLDS.convergence, THRESHOLDS.flatness
DEG = math.radians(1.0)


@pytest.mark.parametrize(
    ("flatness", "error", "theta", "fault"),
    [
        (1.0, 0.0079, 0.79 * DEG, ""),  # just inside every leave tolerance
        (1.0, 0.0081, 0.0, "‖ē‖ 8.1 mm > 8.0 mm"),
        (1.0, 0.0, -0.81 * DEG, "|θ| 0.81° > 0.80°"),
        (0.929, 0.0, 0.0, "Φ 0.929 < 0.93"),
        (0.5, 0.02, 2 * DEG, "‖ē‖ 20.0 mm > 8.0 mm, |θ| 2.00° > 0.80°, Φ 0.500 < 0.93"),
        (1.0, math.nan, 0.0, "‖ē‖ nan mm > 8.0 mm"),
    ],
)
def test_the_placement_holds_within_the_leave_tolerances_only(flatness, error, theta, fault):
    found = placement_fault(estimate(flatness, error, theta), CONVERGENCE, FLATNESS)
    assert found == fault


def test_the_tolerances_follow_the_config():
    tight = ConvergenceConfig(error_m=Hysteresis(0.001, 0.002, above=False), stall_error_m=0.002)
    assert placement_fault(estimate(error=0.003), CONVERGENCE, FLATNESS) == ""
    assert placement_fault(estimate(error=0.003), tight, FLATNESS) == "‖ē‖ 3.0 mm > 2.0 mm"


TARGET = np.zeros((3, 3))


def arrive_home(now: float, max_retakes: int = 1):
    bb = writer()
    keys.write(bb, keys.TIME, now)
    keys.write(bb, keys.TARGET, TARGET)
    leaf = ConfirmPlacement(CONVERGENCE, FLATNESS, max_retakes)
    leaf.setup()
    return bb, leaf


def test_it_waits_for_an_estimate_captured_once_the_pads_are_home():
    bb, leaf = arrive_home(10.0)
    keys.write(bb, keys.ESTIMATE, estimate(error=0.002, timestamp=9.9))  # taken on the way home
    tick(leaf, bb)
    assert leaf.status == Status.RUNNING
    assert "awaiting an estimate" in leaf.feedback_message
    np.testing.assert_array_equal(keys.read(bb, keys.REQUEST).command.as_vector(), LIFT.as_vector())
    keys.write(bb, keys.TIME, 10.05)
    keys.write(bb, keys.ESTIMATE, None)
    tick(leaf, bb)
    assert leaf.status == Status.RUNNING
    assert keys.read(bb, keys.PLACEMENTS) == ()
    keys.write(bb, keys.ESTIMATE, estimate(error=0.002, theta=0.1 * DEG, timestamp=10.0))
    tick(leaf, bb)
    assert leaf.status == Status.SUCCESS
    (check,) = keys.read(bb, keys.PLACEMENTS)
    assert check.confirmed and not check.retake
    assert str(check) == "t=10.0 s at home: ‖ē‖ 2.0 mm, θ 0.10°, Φ 1.000, confirmed"


def home_again(bb, leaf, now: float, error: float) -> None:
    """Done entered again later: the pads home at ``now``, an estimate at ``error``."""
    leaf.stop(Status.INVALID)
    keys.write(bb, keys.TIME, now)
    keys.write(bb, keys.ESTIMATE, estimate(error=error, timestamp=now))
    tick(leaf, bb)


def test_a_placement_found_off_is_taken_up_again_as_often_as_allowed():
    bb, leaf = arrive_home(20.0, max_retakes=2)
    keys.write(bb, keys.ESTIMATE, estimate(error=0.012, timestamp=20.0))
    tick(leaf, bb)
    assert leaf.status == Status.FAILURE
    home_again(bb, leaf, 40.0, 0.011)
    assert leaf.status == Status.FAILURE
    home_again(bb, leaf, 60.0, 0.010)  # no re-take left: the episode ends, saying so
    assert leaf.status == Status.SUCCESS
    assert [str(check) for check in keys.read(bb, keys.PLACEMENTS)] == [
        "t=20.0 s at home: ‖ē‖ 12.0 mm, θ 0.00°, Φ 1.000, off (‖ē‖ 12.0 mm > 8.0 mm): taken up "
        "again (1 of 2)",
        "t=40.0 s at home: ‖ē‖ 11.0 mm, θ 0.00°, Φ 1.000, off (‖ē‖ 11.0 mm > 8.0 mm): taken up "
        "again (2 of 2)",
        "t=60.0 s at home: ‖ē‖ 10.0 mm, θ 0.00°, Φ 1.000, off (‖ē‖ 10.0 mm > 8.0 mm): ended, no "
        "re-take left (2 allowed)",
    ]
    assert not keys.read(bb, keys.PLACEMENTS)[-1].confirmed


def test_a_re_take_that_succeeds_ends_confirmed_and_a_new_target_has_its_own_re_takes():
    bb, leaf = arrive_home(20.0, max_retakes=1)
    keys.write(bb, keys.ESTIMATE, estimate(error=0.012, timestamp=20.0))
    tick(leaf, bb)
    home_again(bb, leaf, 40.0, 0.004)
    assert leaf.status == Status.SUCCESS and keys.read(bb, keys.PLACEMENTS)[-1].confirmed
    keys.write(bb, keys.TARGET, TARGET.copy())  # the next target
    home_again(bb, leaf, 60.0, 0.012)
    assert leaf.status == Status.FAILURE  # taken up again: its re-take is not spent


def test_without_re_takes_the_first_check_ends_the_episode():
    bb, leaf = arrive_home(5.0, max_retakes=0)
    keys.write(bb, keys.ESTIMATE, estimate(error=0.012, timestamp=5.0))
    tick(leaf, bb)
    assert leaf.status == Status.SUCCESS
    assert "ended, no re-take left (0 allowed)" in str(keys.read(bb, keys.PLACEMENTS)[-1])


def test_a_stopped_check_leaves_the_pads_lifted():
    bb, leaf = arrive_home(1.0)
    tick(leaf, bb)
    leaf.stop(Status.INVALID)
    request = keys.read(bb, keys.REQUEST)
    assert request.source == "ConfirmPlacement" and request.phase == "done"
    np.testing.assert_array_equal(request.command.as_vector(), LIFT.as_vector())
