"""Leaf ``ReleaseAndGoHome``: lift both pads off the aligned panel and park them."""

from __future__ import annotations

import numpy as np
import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import LIFT, CommandingLeaf
from behaviors.config import HomeConfig
from control.grasp_points import PadTransferConfig, pad_transfer
from hardware.interfaces import DualArmCommand

Status = py_trees.common.Status


class ReleaseAndGoHome(CommandingLeaf):
    """Release the panel (pads lift in place, so it is not dragged) and move the pads home.

    RUNNING until both pads hover at home, then SUCCESS (``ConfirmPlacement`` follows, or the
    episode ends). Safe on stop: lift.

    Blackboard: reads ``/arms/state``; writes ``/command/request``.

    Args:
        home: the home positions.
        transfer: how the pads lift and move.
        name: the node's name.
    """

    def __init__(
        self, home: HomeConfig, transfer: PadTransferConfig, name: str = "ReleaseAndGoHome"
    ) -> None:
        super().__init__(name, "done")
        self.home = np.array([home.left_xy, home.right_xy], dtype=float)
        self.transfer = transfer

    def safe_command(self) -> DualArmCommand:  # noqa: D102
        return LIFT

    def update(self) -> Status:  # noqa: D102
        arms = keys.read(self.blackboard, keys.ARMS)
        step = pad_transfer(arms, self.home, self.transfer, press=False)
        self.request(step.command)
        distances = f"{step.distances[0] * 1e3:.0f}/{step.distances[1] * 1e3:.0f} mm"
        if step.stage == "arrived":
            self.feedback_message = f"home: pads within {distances} of home"
            return Status.SUCCESS
        self.feedback_message = f"{step.stage}: pads {distances} from home"
        return Status.RUNNING
