"""SendArmCommand: only finite commands reach the arms, and a failing controller lifts the pads."""

import numpy as np
import pytest
from behavior_fakes import Clock, FakeArms, PassThroughController, dual_state, writer
from py_trees.common import Status

from behaviors import keys
from behaviors.actions.commanding_leaf import LIFT, CommandRequest
from behaviors.actions.send_arm_command import SendArmCommand
from control.controller import DualArmController
from control.smoothing import SmoothingError
from hardware.interfaces import ArmCommand, DualArmCommand

PRESS_AND_DRAG = DualArmCommand(ArmCommand(0.05, 0.02, 0.1, 4.0), ArmCommand(-0.05, 0.0, 0.0, 4.0))


class FailingController(PassThroughController):
    """Raises on the steps whose index is in ``failing``; passes the request through otherwise."""

    def __init__(self, failing: set[int]) -> None:
        super().__init__()
        self.failing = failing
        self.steps = 0
        self.resets = 0

    def reset(self) -> None:
        super().reset()
        self.resets += 1

    def step(self, requested, state, grasp_span=None):
        self.steps += 1
        if self.steps - 1 in self.failing:
            raise SmoothingError("Ruckig failed:\n  input out of range")
        return super().step(requested, state, grasp_span)


def sender(controller) -> tuple[SendArmCommand, FakeArms]:
    arms = FakeArms(Clock())
    leaf = SendArmCommand()
    leaf.setup(arms=arms, controller=controller)
    return leaf, arms


def send(leaf: SendArmCommand, arms_state, command=PRESS_AND_DRAG) -> DualArmCommand:
    """Tick ``leaf`` with a coarse request for ``command``; the command it wrote to SENT."""
    bb = writer()
    keys.write(bb, keys.ARMS, arms_state)
    keys.write(bb, keys.REQUEST, CommandRequest(command, "RunCoarsePolicy", "coarse"))
    leaf.tick_once()
    assert leaf.status == Status.SUCCESS
    assert keys.read(bb, keys.REQUEST) is None and keys.read(bb, keys.PHASE) == "coarse"
    return keys.read(bb, keys.SENT)


def test_a_controller_that_raises_lifts_both_pads_in_place_and_says_why():
    controller = FailingController(failing={1})
    leaf, arms = sender(controller)
    resets = controller.resets
    assert send(leaf, dual_state(3.0, 3.0)) == PRESS_AND_DRAG
    sent = send(leaf, dual_state(3.0, 3.0))
    assert sent is LIFT and arms.sent[-1] is LIFT and leaf.sent is LIFT
    assert controller.resets == resets + 1  # starts again from rest
    assert leaf.feedback_message == (
        "RunCoarsePolicy: lifted in place, the controller failed "
        "(SmoothingError: Ruckig failed: input out of range)"
    )
    assert send(leaf, dual_state(3.0, 3.0)) == PRESS_AND_DRAG  # the next tick runs normally
    assert leaf.feedback_message == "RunCoarsePolicy: passed through"


def test_without_an_arm_state_the_real_controller_fails_and_the_pads_lift():
    leaf, arms = sender(DualArmController())
    assert send(leaf, None) is LIFT and arms.sent == [LIFT]
    assert "lifted in place, the controller failed (AttributeError" in leaf.feedback_message


@pytest.mark.parametrize(("signal", "moves"), [("force", True), ("position", False)])
def test_a_non_finite_arm_state_never_yields_a_non_finite_command(signal, moves):
    leaf, arms = sender(DualArmController())
    for tick in range(5):
        state = dual_state(3.0, 3.0, time=0.05 * tick)
        getattr(state.left, signal)[1] = np.nan  # set in place: ArmState refuses it when built
        sent = send(leaf, state)
        assert sent is arms.sent[-1]
        assert np.all(np.isfinite(sent.as_vector()))
        for arm in (sent.left, sent.right):
            assert arm.profile is not None and np.all(np.isfinite(arm.profile))
    twists = np.abs(sent.as_vector()[[0, 1, 2, 4, 5, 6]])
    if moves:  # a NaN force leaves the pads' places known: the filter's limits still apply
        assert twists.max() > 0.0
    else:  # a NaN position leaves the workspace limits unknown: the filter stops the twists
        assert twists.max() == 0.0 and "safe stop" in leaf.feedback_message
