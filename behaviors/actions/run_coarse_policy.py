"""Leaf ``RunCoarsePolicy``: the coarse phase, driven by a :class:`CoarsePolicy`."""

from __future__ import annotations

import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import CommandingLeaf
from control.policies.base import CoarseObservation, CoarsePolicy

Status = py_trees.common.Status


class RunCoarsePolicy(CommandingLeaf):
    """Flatten and coarsely align the fabric with the coarse policy (expert or MACT).

    Builds the observation ``s_t`` from the blackboard, asks the policy for the 8-D action and
    requests it. Always RUNNING: the coarse phase is the fallback and ends only when a guard of
    a higher-priority phase takes over. Before the first estimate it holds still. The policy is
    reset each time the phase is entered. Safe on stop: hold.

    Blackboard: reads ``/time/now``, ``/arms/state``, ``/camera/frame``, ``/fabric/estimate``,
    ``/task/target``; writes ``/command/request``.

    Setup keyword arguments:
        coarse_policy: the :class:`~control.policies.base.CoarsePolicy`.
    """

    def __init__(self, name: str = "RunCoarsePolicy") -> None:
        super().__init__(name, "coarse", reads=(keys.TIME, keys.FRAME, keys.ESTIMATE, keys.TARGET))
        self.policy: CoarsePolicy | None = None

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.policy = kwargs["coarse_policy"]

    def initialise(self) -> None:  # noqa: D102
        self.policy.reset()

    def update(self) -> Status:  # noqa: D102
        bb = self.blackboard
        estimate = keys.read(bb, keys.ESTIMATE)
        if estimate is None:
            self.request(self.safe_command())
            self.feedback_message = "holding: no fabric estimate yet"
            return Status.RUNNING
        observation = CoarseObservation(
            target=keys.read(bb, keys.TARGET),
            estimate=estimate,
            frame=keys.read(bb, keys.FRAME),
            arms=keys.read(bb, keys.ARMS),
            time=keys.read(bb, keys.TIME),
        )
        action = self.policy.act(observation)
        self.request(action)
        self.feedback_message = (
            f"coarse: ‖ē‖={estimate.mean_error_norm:.3f} m, Φ={estimate.flatness:.2f}, "
            f"F_z^d=({action.left.fz:.1f}, {action.right.fz:.1f}) N"
        )
        return Status.RUNNING
