"""StopAndLift: lift in place until both pads are off the fabric or the lift times out."""

import numpy as np
import pytest
from behavior_fakes import dual_state, writer
from py_trees.common import Status

from behaviors import keys
from behaviors.actions.commanding_leaf import LIFT
from behaviors.actions.stop_and_lift import StopAndLift
from behaviors.config import SafetyConfig

R, S = Status.RUNNING, Status.SUCCESS
LIMITS = SafetyConfig()
UP, OUT = LIMITS.lifted_force_n, LIMITS.lift_timeout_s
FAULT = "left pad force 25.0 N over 20.0 N"


def states(now: float, left_fz: float, right_fz: float):
    """Both arms' states with these F_z, set in place (``ArmState`` refuses a NaN when built)."""
    arms = dual_state(time=now)
    arms.left.force[2], arms.right.force[2] = left_fz, right_fz
    return arms


def tick(leaf: StopAndLift, now: float, pads: tuple[float, float] | None) -> Status:
    """Tick ``leaf`` at ``now`` with the pads' F_z (None: no arm state) and check its request."""
    bb = writer()
    keys.write(bb, keys.TIME, now)
    keys.write(bb, keys.FAULT, FAULT)
    keys.write(bb, keys.ARMS, None if pads is None else states(now, *pads))
    keys.write(bb, keys.REQUEST, None)
    leaf.tick_once()
    request = keys.read(bb, keys.REQUEST)
    np.testing.assert_array_equal(request.command.as_vector(), LIFT.as_vector())
    assert (request.source, request.phase, request.fallback) == ("StopAndLift", "safety", False)
    assert FAULT in leaf.feedback_message
    return leaf.status


SCRIPTS = {
    "running while a pad presses, done once both are below lifted_force_n": [
        (0.0, (8.0, 8.0), R),
        (0.25, (UP + 0.01, UP - 0.01), R),  # the left pad still presses
        (0.5, (UP - 0.01, UP + 0.01), R),  # the right pad still presses
        (0.75, (UP, UP - 0.01), R),  # at the threshold still counts as pressing
        (1.0, (UP - 0.01, UP - 0.01), S),
        (1.25, (UP + 0.01, 0.0), R),  # ticked again: pressing again, lifting again
        (1.5, (0.0, 0.0), S),
    ],
    "gives up after lift_timeout_s when the arm state is lost": [
        (0.0, None, R),
        (OUT - 0.25, None, R),
        (OUT, None, S),
        (OUT + 0.25, None, R),  # re-initialised: the timeout counts from here
        (2 * OUT, None, R),
        (2 * OUT + 0.25, None, S),
    ],
    "gives up after lift_timeout_s when a pad keeps pressing": [
        (0.0, (8.0, 0.0), R),
        (OUT - 0.25, (8.0, 0.0), R),
        (OUT, (8.0, 0.0), S),
    ],
    "a non-finite force on either pad never counts as lifted": [
        (0.0, (0.0, float("nan")), R),
        (0.25, (float("nan"), 0.0), R),
        (OUT, (0.0, float("nan")), S),
    ],
}


@pytest.mark.parametrize("script", SCRIPTS)
def test_status_each_tick_and_lift_requested_every_tick(script):
    leaf = StopAndLift(LIMITS)
    for now, pads, expected in SCRIPTS[script]:
        assert tick(leaf, now, pads) == expected, (now, pads, leaf.feedback_message)


def test_the_feedback_says_whether_the_pads_were_confirmed_lifted():
    leaf = StopAndLift(LIMITS)
    tick(leaf, 0.0, (8.0, 8.0))
    assert leaf.feedback_message == f"stopping and lifting ({FAULT})"
    tick(leaf, OUT, (8.0, 8.0))
    assert leaf.feedback_message == f"stopped, pads not confirmed lifted ({FAULT})"
    tick(leaf, OUT + 0.25, (0.0, 0.0))
    assert leaf.feedback_message == f"stopped, pads lifted ({FAULT})"


def test_stopped_and_restarted_its_timeout_starts_again():
    leaf = StopAndLift(LIMITS)
    assert tick(leaf, 0.0, (8.0, 8.0)) == R
    assert tick(leaf, OUT - 0.25, (8.0, 8.0)) == R
    leaf.stop(Status.INVALID)  # e.g. the runtime stops the tree between targets
    assert tick(leaf, OUT, (8.0, 8.0)) == R
    assert tick(leaf, 2 * OUT - 0.25, (8.0, 8.0)) == R
    assert tick(leaf, 2 * OUT, (8.0, 8.0)) == S


def test_stopped_it_files_lift_as_its_fallback():
    leaf = StopAndLift(LIMITS)
    tick(leaf, 0.0, (8.0, 8.0))
    bb = writer()
    keys.write(bb, keys.REQUEST, None)  # SendArmCommand consumed the tick's request
    leaf.stop(Status.INVALID)
    request = keys.read(bb, keys.REQUEST)
    np.testing.assert_array_equal(request.command.as_vector(), LIFT.as_vector())
    assert request.fallback


def test_the_thresholds_come_from_the_config():
    leaf = StopAndLift(SafetyConfig(lifted_force_n=2.0, lift_timeout_s=0.5))
    assert tick(leaf, 0.0, (1.9, 2.0)) == R
    assert tick(leaf, 0.25, (1.9, 1.9)) == S
    assert tick(leaf, 0.5, None) == R
    assert tick(leaf, 1.0, None) == S
