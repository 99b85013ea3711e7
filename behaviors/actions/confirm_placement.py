"""Leaf ``ConfirmPlacement``: check the released panel once the pads are home."""

from __future__ import annotations

import math

import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import LIFT, CommandingLeaf
from behaviors.config import ConvergenceConfig, Hysteresis
from hardware.interfaces import DualArmCommand
from perception.estimator import FabricEstimate

Status = py_trees.common.Status


def placement_fault(
    estimate: FabricEstimate, convergence: ConvergenceConfig, flatness: Hysteresis
) -> str:
    """Why ``estimate`` does not confirm the placement ('' when it does).

    The placement holds while the panel is within the *leave* tolerances of convergence and
    the flatness guard: what kept the tree in Done still holds with the whole panel in view.
    """
    error, angle = estimate.mean_error_norm, abs(estimate.pose_error.theta)
    faults = []
    if not error <= convergence.error_m.leave:
        faults.append(f"‖ē‖ {error * 1e3:.1f} mm > {convergence.error_m.leave * 1e3:.1f} mm")
    if not angle <= convergence.angle_rad.leave:
        faults.append(
            f"|θ| {math.degrees(angle):.2f}° > {math.degrees(convergence.angle_rad.leave):.2f}°"
        )
    if not estimate.flatness >= flatness.leave:
        faults.append(f"Φ {estimate.flatness:.3f} < {flatness.leave:.2f}")
    return ", ".join(faults)


class ConfirmPlacement(CommandingLeaf):
    """Confirm the placement on the first estimate captured with the pads home.

    While the pads press, they and the arms hide part of the panel, and the estimate that
    declared convergence may be off by more than the tolerance; with the pads home the panel is
    in full view. RUNNING, the pads hovering in place, until an estimate captured at or after
    the leaf's first tick arrives; then SUCCESS (which ends the episode) if that estimate is
    within the leave tolerances of convergence and flat (the flatness guard's leave
    threshold), else FAILURE: ``Done`` fails and the tree takes the panel up again from where
    it lies (handoff and servoing, or the coarse phase). Each verdict is appended to
    ``/episode/placements``. Safe on stop: lift.

    Blackboard: reads ``/arms/state``, ``/time/now``, ``/fabric/estimate``,
    ``/episode/placements``; writes ``/command/request``, ``/episode/placements``.

    Args:
        convergence: the convergence rule, whose leave tolerances the placement must meet.
        flatness: the flatness guard's thresholds; the panel must be flat to its leave one.
        name: the node's name.
    """

    def __init__(
        self,
        convergence: ConvergenceConfig,
        flatness: Hysteresis,
        name: str = "ConfirmPlacement",
    ) -> None:
        super().__init__(
            name,
            "done",
            reads=(keys.TIME, keys.ESTIMATE, keys.PLACEMENTS),
            writes=(keys.PLACEMENTS,),
        )
        self.convergence = convergence
        self.flatness = flatness
        self.home_since = math.inf

    def setup(self, **kwargs) -> None:  # noqa: D102
        keys.write(self.blackboard, keys.PLACEMENTS, ())

    def initialise(self) -> None:  # noqa: D102
        self.home_since = keys.read(self.blackboard, keys.TIME)

    def safe_command(self) -> DualArmCommand:  # noqa: D102
        return LIFT

    def update(self) -> Status:  # noqa: D102
        self.request(LIFT)
        estimate: FabricEstimate | None = keys.read(self.blackboard, keys.ESTIMATE)
        if estimate is None or estimate.timestamp < self.home_since:
            self.feedback_message = (
                f"pads home since t={self.home_since:.2f} s: awaiting an estimate"
            )
            return Status.RUNNING
        fault = placement_fault(estimate, self.convergence, self.flatness)
        measured = (
            f"‖ē‖ {estimate.mean_error_norm * 1e3:.1f} mm, "
            f"θ {math.degrees(estimate.pose_error.theta):.2f}°, Φ {estimate.flatness:.3f}"
        )
        verdict = f"off ({fault}): taken up again" if fault else "confirmed"
        placements = keys.read(self.blackboard, keys.PLACEMENTS, ())
        message = f"t={estimate.timestamp:.1f} s at home: {measured}, {verdict}"
        keys.write(self.blackboard, keys.PLACEMENTS, (*placements, message))
        self.feedback_message = message
        return Status.FAILURE if fault else Status.SUCCESS
