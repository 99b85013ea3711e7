"""Leaf ``ServoToTarget``: fine alignment with the visual-servoing law ``a = -λ L⁺ ē^p``."""

from __future__ import annotations

import math

import numpy as np
import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import CommandingLeaf, hold
from control.visual_servo import VisualServo

Status = py_trees.common.Status


class ServoToTarget(CommandingLeaf):
    """Drive the grasped panel onto the target with :class:`~control.visual_servo.VisualServo`.

    The grasp points are the pads' current positions. Always RUNNING: ``HasConverged`` (Done)
    ends the phase, a dropped guard falls back to handoff or coarse. While the estimate reports
    the pads hiding more than ``max_occlusion`` of the panel's vertices, the leaf does not act on
    it: the pads hold still, pressing (the estimate degrades steeply past 40 % occlusion). Safe
    on stop: hold.

    Blackboard: reads ``/arms/state``, ``/fabric/estimate``, ``/task/target``; writes
    ``/command/request``.

    Setup keyword arguments:
        visual_servo: the :class:`~control.visual_servo.VisualServo` law.

    Args:
        max_occlusion: occlusion fraction above which the pads hold instead of servoing; None:
            always servo.
        name: the node's name.
    """

    def __init__(self, max_occlusion: float | None = None, name: str = "ServoToTarget") -> None:
        super().__init__(name, "servo", reads=(keys.ESTIMATE, keys.TARGET))
        self.max_occlusion = max_occlusion
        self.law: VisualServo | None = None

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.law = kwargs["visual_servo"]

    def update(self) -> Status:  # noqa: D102
        arms = keys.read(self.blackboard, keys.ARMS)
        estimate = keys.read(self.blackboard, keys.ESTIMATE)
        occlusion = estimate.occlusion_fraction
        if self.max_occlusion is not None and occlusion > self.max_occlusion:
            self.request(hold(self.last_request))
            self.feedback_message = (
                f"holding: the pads hide {occlusion:.0%} of the panel "
                f"(over {self.max_occlusion:.0%})"
            )
            return Status.RUNNING
        pads = np.stack([arms.left.position, arms.right.position])
        result = self.law.command(estimate.vertices, keys.read(self.blackboard, keys.TARGET), pads)
        self.request(result.command)
        error = result.error
        self.feedback_message = (
            f"servo: ‖p‖={error.translation_norm * 1e3:.1f} mm, θ={math.degrees(error.theta):.2f}°,"
            f" saturation {result.saturation:.2f}"
        )
        return Status.RUNNING
