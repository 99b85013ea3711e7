"""Guard ``IsFabricFlat``: flatness Φ ≥ ε_Φ, with hysteresis and a count of estimates to leave."""

from __future__ import annotations

import math

import py_trees

from behaviors import keys
from behaviors.conditions.hysteresis_guard import HysteresisGuard
from behaviors.config import Hysteresis

Status = py_trees.common.Status


class IsFabricFlat(HysteresisGuard):
    """SUCCESS while the estimated flatness Φ is above its threshold.

    Once on, the guard switches off only after ``leave_estimates`` consecutive fresh estimates
    below the leave threshold: the learned estimate's Φ of a flat panel wavers by a few
    hundredths from frame to frame while the arms move over it, and a single low frame would
    end a handoff that then starts again from the beginning. A missing or non-finite Φ switches
    it off at once.

    Blackboard: reads ``/fabric/estimate``.

    Args:
        hysteresis: thresholds on Φ (default config: on at 0.95, off below 0.93).
        leave_estimates: consecutive fresh estimates below the leave threshold that switch the
            guard off, >= 1.
        name: the node's name.
    """

    READS = (keys.ESTIMATE,)
    QUANTITY = "Φ"

    def __init__(
        self, hysteresis: Hysteresis, leave_estimates: int = 1, name: str = "IsFabricFlat"
    ) -> None:
        if leave_estimates < 1:
            raise ValueError(f"leave_estimates must be >= 1, got {leave_estimates}")
        super().__init__(name, hysteresis)
        self.leave_estimates = leave_estimates
        self._below = 0
        self._last_below: float | None = None

    def reset(self) -> None:  # noqa: D102
        super().reset()
        self._below, self._last_below = 0, None

    def value(self) -> float | None:  # noqa: D102
        estimate = keys.read(self.blackboard, keys.ESTIMATE)
        return None if estimate is None else estimate.flatness

    def update(self) -> Status:  # noqa: D102
        estimate = keys.read(self.blackboard, keys.ESTIMATE)
        leaving = (
            self.active
            and estimate is not None
            and math.isfinite(estimate.flatness)
            and not self.hysteresis.update(True, estimate.flatness)
        )
        if not leaving:
            self._below, self._last_below = 0, None
            return super().update()
        if estimate.timestamp != self._last_below:
            self._below, self._last_below = self._below + 1, estimate.timestamp
        if self._below < self.leave_estimates:
            self.feedback_message = (
                f"Φ={estimate.flatness:.4g} < {self.hysteresis.leave:.4g} on "
                f"{self._below} of {self.leave_estimates} estimates: holds"
            )
            return Status.SUCCESS
        self._below, self._last_below = 0, None
        return super().update()
