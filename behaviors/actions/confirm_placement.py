"""Leaf ``ConfirmPlacement``: check the released panel once the pads are home."""

from __future__ import annotations

import math
from dataclasses import dataclass

import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import LIFT, CommandingLeaf
from behaviors.config import ConvergenceConfig, Hysteresis
from hardware.interfaces import DualArmCommand
from perception.estimator import FabricEstimate

Status = py_trees.common.Status


@dataclass(frozen=True)
class PlacementCheck:
    """One check of the released panel with the pads home.

    Attributes:
        time_s: capture time of the estimate checked, s.
        error_m: its ‖ē‖, m.
        theta_rad: its θ, rad.
        flatness: its Φ.
        fault: why the placement is off, '' when it is confirmed.
        retake: whether the panel is taken up again (else the episode ends).
        retakes: re-takes of this target so far, this one included.
        max_retakes: re-takes allowed per target.
    """

    time_s: float
    error_m: float
    theta_rad: float
    flatness: float
    fault: str
    retake: bool
    retakes: int
    max_retakes: int

    @property
    def confirmed(self) -> bool:
        """Whether the placement was within the tolerances."""
        return not self.fault

    def __str__(self) -> str:
        measured = (
            f"‖ē‖ {self.error_m * 1e3:.1f} mm, θ {math.degrees(self.theta_rad):.2f}°, "
            f"Φ {self.flatness:.3f}"
        )
        if self.confirmed:
            verdict = "confirmed"
        elif self.retake:
            verdict = f"off ({self.fault}): taken up again ({self.retakes} of {self.max_retakes})"
        else:
            verdict = f"off ({self.fault}): ended, no re-take left ({self.max_retakes} allowed)"
        return f"t={self.time_s:.1f} s at home: {measured}, {verdict}"


def placement_fault(
    estimate: FabricEstimate, convergence: ConvergenceConfig, flatness: Hysteresis
) -> str:
    """Why ``estimate`` does not confirm the placement ('' when it does).

    The placement holds while the panel is within the *leave* tolerances of convergence and
    the flatness guard: what kept the tree in Done still holds with the whole panel in view.
    """
    error, angle = estimate.mean_error_norm, abs(estimate.pose_error.theta)
    faults = []
    if not convergence.error_m.update(True, error):
        faults.append(f"‖ē‖ {error * 1e3:.1f} mm > {convergence.error_m.leave * 1e3:.1f} mm")
    if not convergence.angle_rad.update(True, angle):
        faults.append(
            f"|θ| {math.degrees(angle):.2f}° > {math.degrees(convergence.angle_rad.leave):.2f}°"
        )
    if not flatness.update(True, estimate.flatness):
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
    it lies (handoff and servoing, or the coarse phase). Once ``max_retakes`` re-takes of the
    current target have failed like that, the next check is SUCCESS whatever it finds. Each
    check is appended to ``/episode/placements`` as a :class:`PlacementCheck`. Safe on stop:
    lift.

    Blackboard: reads ``/arms/state``, ``/time/now``, ``/fabric/estimate``, ``/task/target``,
    ``/episode/placements``; writes ``/command/request``, ``/episode/placements``.

    Args:
        convergence: the convergence rule, whose leave tolerances the placement must meet.
        flatness: the flatness guard's thresholds; the panel must be flat to its leave one.
        max_retakes: how many times one target's panel is taken up again at most.
        name: the node's name.
    """

    def __init__(
        self,
        convergence: ConvergenceConfig,
        flatness: Hysteresis,
        max_retakes: int = 1,
        name: str = "ConfirmPlacement",
    ) -> None:
        super().__init__(
            name,
            "done",
            reads=(keys.TIME, keys.ESTIMATE, keys.TARGET, keys.PLACEMENTS),
            writes=(keys.PLACEMENTS,),
        )
        self.convergence = convergence
        self.flatness = flatness
        self.max_retakes = max_retakes
        self.home_since = math.inf
        self.retakes = 0
        self._target = None

    def setup(self, **kwargs) -> None:  # noqa: D102
        keys.write(self.blackboard, keys.PLACEMENTS, ())

    def initialise(self) -> None:  # noqa: D102
        self.home_since = keys.read(self.blackboard, keys.TIME)
        target = keys.read(self.blackboard, keys.TARGET)
        if target is not self._target:
            self._target, self.retakes = target, 0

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
        retake = bool(fault) and self.retakes < self.max_retakes
        self.retakes += retake
        check = PlacementCheck(
            time_s=float(estimate.timestamp),
            error_m=estimate.mean_error_norm,
            theta_rad=float(estimate.pose_error.theta),
            flatness=float(estimate.flatness),
            fault=fault,
            retake=retake,
            retakes=self.retakes,
            max_retakes=self.max_retakes,
        )
        placements = keys.read(self.blackboard, keys.PLACEMENTS, ())
        keys.write(self.blackboard, keys.PLACEMENTS, (*placements, check))
        self.feedback_message = str(check)
        return Status.FAILURE if retake else Status.SUCCESS
