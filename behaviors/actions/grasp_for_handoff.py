"""Leaf ``GraspForHandoff``: choose two grasp points on the flat panel and press on them."""

from __future__ import annotations

import numpy as np
import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import CommandingLeaf
from control.grasp_points import (
    GraspPointConfig,
    GraspPointError,
    PadTransferConfig,
    choose_grasp_points,
    pad_transfer,
)

Status = py_trees.common.Status


class GraspForHandoff(CommandingLeaf):
    """Hand the flat, roughly aligned panel over to visual servoing.

    On entry it chooses two grasp points (:func:`~control.grasp_points.choose_grasp_points`)
    on the current estimate; then pads touching the fabric lift, both move in the air above
    their points and press there. RUNNING while it does so and while it holds the grasp (the
    servo phase takes over once ``AreBothArmsGrasping`` holds); FAILURE when no grasp points
    qualify, which leaves the coarse phase in charge. Safe on stop: hold (a pressing pad keeps
    the panel where it is).

    Blackboard: reads ``/arms/state``, ``/fabric/estimate``; writes ``/command/request``,
    ``/handoff/grasp_points``.

    Setup keyword arguments:
        template: the :class:`~perception.template.TemplateMesh` (its faces give the outline).

    Args:
        grasp_points: constraints on the grasp points.
        transfer: how the pads lift, move and press.
        name: the node's name.
    """

    def __init__(
        self,
        grasp_points: GraspPointConfig,
        transfer: PadTransferConfig,
        name: str = "GraspForHandoff",
    ) -> None:
        super().__init__(name, "handoff", reads=(keys.ESTIMATE,), writes=(keys.GRASPS,))
        self.grasp_config = grasp_points
        self.transfer = transfer
        self.faces: np.ndarray | None = None
        self.grasps: np.ndarray | None = None

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.faces = kwargs["template"].faces

    def initialise(self) -> None:  # noqa: D102
        self.grasps = None

    def update(self) -> Status:  # noqa: D102
        arms = keys.read(self.blackboard, keys.ARMS)
        if self.grasps is None:
            estimate = keys.read(self.blackboard, keys.ESTIMATE)
            pads = np.stack([arms.left.position[:2], arms.right.position[:2]])
            try:
                points = choose_grasp_points(estimate.vertices, self.faces, pads, self.grasp_config)
            except GraspPointError as error:
                self.feedback_message = f"no grasp points: {error}"
                return Status.FAILURE
            self.grasps = points.as_array()
            keys.write(self.blackboard, keys.GRASPS, self.grasps)
        step = pad_transfer(arms, self.grasps, self.transfer, press=True)
        self.request(step.command)
        self.feedback_message = (
            f"{step.stage}: pads {step.distances[0] * 1e3:.0f}/{step.distances[1] * 1e3:.0f} mm "
            f"from the grasp points, F_z=({arms.left.fz:.1f}, {arms.right.fz:.1f}) N"
        )
        return Status.RUNNING
