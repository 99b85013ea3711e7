"""Leaf ``RunCoarsePolicy``: the coarse phase, driven by a :class:`CoarsePolicy`."""

from __future__ import annotations

import numpy as np
import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import CommandingLeaf
from control.grasp_span import grasp_span
from control.policies.base import CoarseObservation, CoarsePolicy
from perception.template import TemplateMesh

Status = py_trees.common.Status


class RunCoarsePolicy(CommandingLeaf):
    """Flatten and coarsely align the fabric with the coarse policy (expert or MACT).

    Builds the observation ``s_t`` from the blackboard, asks the policy for the 8-D action and
    requests it. A pull with both pads may lengthen the pad distance up to the rest length of
    the grasped fabric between them (:func:`~control.grasp_span.grasp_span` on the estimate), so
    pulling a wrinkle out is not held to the servo phase's fixed-distance band. Always RUNNING:
    the coarse phase is the fallback and ends only when a guard of a higher-priority phase takes
    over. Before the first estimate, and while the estimate is older than
    ``max_estimate_age_s`` (a camera or estimator outage), it holds still rather than act on a
    stale mesh. The policy is reset each time the phase is entered. Safe on stop: hold.

    Blackboard: reads ``/time/now``, ``/arms/state``, ``/camera/frame``, ``/fabric/estimate``,
    ``/fabric/estimate_age``, ``/task/target``; writes ``/command/request``.

    Setup keyword arguments:
        coarse_policy: the :class:`~control.policies.base.CoarsePolicy`.
        template: the :class:`~perception.template.TemplateMesh` (rest lengths of the grasp span).

    Args:
        max_estimate_age_s: estimate age above which the phase holds still, s.
        name: the node's name.
    """

    def __init__(self, max_estimate_age_s: float = 0.5, name: str = "RunCoarsePolicy") -> None:
        reads = (keys.TIME, keys.FRAME, keys.ESTIMATE, keys.ESTIMATE_AGE, keys.TARGET)
        super().__init__(name, "coarse", reads=reads)
        self.max_estimate_age_s = max_estimate_age_s
        self.policy: CoarsePolicy | None = None
        self.template: TemplateMesh | None = None

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.policy = kwargs["coarse_policy"]
        self.template = kwargs["template"]

    def initialise(self) -> None:  # noqa: D102
        self.policy.reset()

    def update(self) -> Status:  # noqa: D102
        bb = self.blackboard
        estimate = keys.read(bb, keys.ESTIMATE)
        if estimate is None:
            self.request(self.safe_command())
            self.feedback_message = "holding: no fabric estimate yet"
            return Status.RUNNING
        age = keys.read(bb, keys.ESTIMATE_AGE)
        if age > self.max_estimate_age_s:
            self.request(self.safe_command())
            self.feedback_message = f"holding: the fabric estimate is {age:.2f} s old"
            return Status.RUNNING
        observation = CoarseObservation(
            target=keys.read(bb, keys.TARGET),
            estimate=estimate,
            frame=keys.read(bb, keys.FRAME),
            arms=keys.read(bb, keys.ARMS),
            time=keys.read(bb, keys.TIME),
        )
        action = self.policy.act(observation)
        arms = observation.arms
        pads = np.stack([arms.left.position[:2], arms.right.position[:2]])
        self.request(action, grasp_span(self.template, estimate.vertices, pads))
        self.feedback_message = (
            f"coarse: ‖ē‖={estimate.mean_error_norm:.3f} m, Φ={estimate.flatness:.2f}, "
            f"F_z^d=({action.left.fz:.1f}, {action.right.fz:.1f}) N"
        )
        return Status.RUNNING
