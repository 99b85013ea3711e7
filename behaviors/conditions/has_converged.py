"""Guard ``HasConverged``: the final tolerance is met and held, or there is no more progress."""

from __future__ import annotations

import math
from collections import deque

import py_trees

from behaviors import keys
from behaviors.config import ConvergenceConfig
from behaviors.stateful import StatefulBehaviour

Status = py_trees.common.Status


class ConvergenceMonitor:
    """Decides convergence from a stream of (‖ē‖, |θ|) samples, one per fresh estimate.

    See :class:`~behaviors.config.ConvergenceConfig` for the rule.

    Args:
        config: tolerances, hold and stall windows.
    """

    def __init__(self, config: ConvergenceConfig) -> None:
        self.config = config
        self.converged = False
        self.reason = ""
        self._held = 0
        self._window: deque[float] = deque(maxlen=config.stall_estimates)

    def reset(self) -> None:
        """Forget all samples."""
        self.converged = False
        self.reason = ""
        self._held = 0
        self._window.clear()

    def update(self, error_norm: float, angle: float, servoing: bool = True) -> bool:
        """Add one sample and return whether the servoing has converged.

        Args:
            error_norm: ‖ē‖ of the estimate, m.
            angle: θ of the estimate, rad.
            servoing: whether the pads were servoing the panel when it was taken; only such
                samples count towards a stall (a panel nobody moves makes no progress either).
        """
        cfg = self.config
        angle = abs(angle)
        if not (math.isfinite(error_norm) and math.isfinite(angle)):
            self.reset()
            return False
        if self.converged:
            self.converged = cfg.error_m.update(True, error_norm) and cfg.angle_rad.update(
                True, angle
            )
            if not self.converged:
                self.reset()
            return self.converged
        within = cfg.error_m.update(False, error_norm) and cfg.angle_rad.update(False, angle)
        self._held = self._held + 1 if within else 0
        if servoing:
            self._window.append(error_norm)
        else:
            self._window.clear()
        if self._held >= cfg.hold_estimates:
            self.converged, self.reason = True, f"within tolerance for {self._held} estimates"
        elif self._stalled(error_norm, angle):
            self.converged, self.reason = True, f"no progress over {cfg.stall_estimates} estimates"
        return self.converged

    def _stalled(self, error_norm: float, angle: float) -> bool:
        cfg = self.config
        if len(self._window) < cfg.stall_estimates:
            return False
        if error_norm > cfg.stall_error_m or angle > cfg.stall_angle_rad:
            return False
        return self._window[0] - min(self._window) < cfg.min_progress_m


class HasConverged(StatefulBehaviour):
    """SUCCESS once the fabric has converged onto the target, until it leaves the tolerance.

    Converged means ‖ē‖ ≤ 5 mm and |θ| ≤ 0.5° (default) on K consecutive fresh estimates, or
    within the stall tolerance without further progress while servoing (the previous tick was
    commanded by the servo phase: a panel waiting for a handoff makes no progress either, and
    is not done for it); it switches off again only past the leave tolerances (hysteresis). A
    tick that sees the same estimate as the one before adds nothing; a tick on which the guard
    was not evaluated starts the count again.

    Blackboard: reads ``/fabric/estimate``, ``/episode/phase``.

    Args:
        config: the convergence rule.
        name: the node's name.
    """

    def __init__(self, config: ConvergenceConfig, name: str = "HasConverged") -> None:
        super().__init__(name)
        self.monitor = ConvergenceMonitor(config)
        self.last_estimate_time: float | None = None
        self.blackboard = keys.attach(self, reads=(keys.ESTIMATE, keys.PHASE))

    def reset(self) -> None:  # noqa: D102
        self.monitor.reset()
        self.last_estimate_time = None

    def update(self) -> Status:  # noqa: D102
        estimate = keys.read(self.blackboard, keys.ESTIMATE)
        if estimate is None:
            self.reset()
            self.feedback_message = "no estimate yet"
            return Status.FAILURE
        error, angle = estimate.mean_error_norm, estimate.pose_error.theta
        if estimate.timestamp != self.last_estimate_time:
            self.last_estimate_time = estimate.timestamp
            servoing = keys.read(self.blackboard, keys.PHASE) == "servo"
            self.monitor.update(error, angle, servoing)
        converged = self.monitor.converged
        state = f"converged ({self.monitor.reason})" if converged else "not converged"
        self.feedback_message = f"‖ē‖={error:.4f} m, θ={math.degrees(angle):.2f}°: {state}"
        return Status.SUCCESS if converged else Status.FAILURE
