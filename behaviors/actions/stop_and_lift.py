"""Leaf ``StopAndLift``: the child of the ``Safety`` guard."""

from __future__ import annotations

import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import LIFT, CommandingLeaf
from behaviors.config import SafetyConfig
from hardware.interfaces import DualArmCommand

Status = py_trees.common.Status


class StopAndLift(CommandingLeaf):
    """Stop all motion and lift both pads in place.

    RUNNING until both pads feel an F_z below ``lifted_force_n`` (a non-finite F_z never is), or
    until ``lift_timeout_s`` has passed since it was (re-)initialised, e.g. when the arm state is
    lost; then SUCCESS, which ends the episode with a safety stop. Requests the lift on every
    tick. Safe on stop: lift.

    Blackboard: reads ``/time/now``, ``/arms/state``, ``/safety/fault``; writes
    ``/command/request``.

    Args:
        config: the safety limits.
        name: the node's name.
    """

    def __init__(self, config: SafetyConfig, name: str = "StopAndLift") -> None:
        super().__init__(name, "safety", reads=(keys.TIME, keys.FAULT))
        self.config = config
        self.started: float | None = None

    def safe_command(self) -> DualArmCommand:  # noqa: D102
        return LIFT

    def initialise(self) -> None:  # noqa: D102
        self.started = None

    def update(self) -> Status:  # noqa: D102
        now = keys.read(self.blackboard, keys.TIME)
        self.started = now if self.started is None else self.started
        self.request(LIFT)
        fault = keys.read(self.blackboard, keys.FAULT, "")
        arms = keys.read(self.blackboard, keys.ARMS)
        lifted = arms is not None and all(  # a NaN force is never below the threshold
            fz < self.config.lifted_force_n for fz in (arms.left.fz, arms.right.fz)
        )
        if lifted:
            self.feedback_message = f"stopped, pads lifted ({fault})"
            return Status.SUCCESS
        if now - self.started >= self.config.lift_timeout_s:
            self.feedback_message = f"stopped, pads not confirmed lifted ({fault})"
            return Status.SUCCESS
        self.feedback_message = f"stopping and lifting ({fault})"
        return Status.RUNNING
