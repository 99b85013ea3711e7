"""Condition of the ``Safety`` branch: force limit, stale sensors, non-finite values, e-stop."""

from __future__ import annotations

import numpy as np
import py_trees

from behaviors import keys
from behaviors.config import SafetyConfig


class IsSafetyStopRequired:
    """Callable condition for the ``Safety`` EternalGuard; True once any limit is violated.

    A violation latches: the robot stays stopped until the tree is rebuilt (a human must look
    at it). The first violation's reason is written to ``/safety/fault``. Checked, in order:
    the e-stop, the arm states (present, finite, not older than ``max_arm_age_s``, contact
    force magnitudes within ``max_force_n``), the camera frame (present, not older than
    ``max_frame_age_s``) and the fabric estimate (finite, not older than
    ``max_estimate_age_s``).

    Blackboard: reads ``/time/now``, ``/safety/estop``, ``/arms/state``, ``/camera/frame``,
    ``/fabric/estimate``, ``/fabric/estimate_age``; writes ``/safety/fault``.

    Args:
        config: the limits.
    """

    READS = (keys.TIME, keys.ESTOP, keys.ARMS, keys.FRAME, keys.ESTIMATE, keys.ESTIMATE_AGE)

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.fault = ""
        self.blackboard = py_trees.blackboard.Client(name="IsSafetyStopRequired")
        keys.register(self.blackboard, reads=self.READS, writes=(keys.FAULT,))

    def __call__(self) -> bool:
        """Whether the robot must stop (now or since an earlier violation)."""
        if not self.fault:
            self.fault = self._violation()
        keys.write(self.blackboard, keys.FAULT, self.fault)
        return bool(self.fault)

    def _violation(self) -> str:
        cfg, bb = self.config, self.blackboard
        now = keys.read(bb, keys.TIME)
        if keys.read(bb, keys.ESTOP, False):
            return "e-stop pressed"
        arms = keys.read(bb, keys.ARMS)
        if arms is None:
            return "no arm state"
        if not np.all(np.isfinite(arms.as_vector())):
            return "non-finite arm state"
        arm_age = now - min(arms.left.timestamp, arms.right.timestamp)
        if arm_age > cfg.max_arm_age_s:
            return f"arm state {arm_age:.2f} s old (limit {cfg.max_arm_age_s} s)"
        for side in ("left", "right"):
            force = float(np.linalg.norm(arms.side(side).force))
            if force > cfg.max_force_n:
                return f"{side} pad force {force:.1f} N over {cfg.max_force_n} N"
        frame = keys.read(bb, keys.FRAME)
        if frame is None:
            return "no camera frame"
        if now - frame.timestamp > cfg.max_frame_age_s:
            return f"camera frame {now - frame.timestamp:.2f} s old (limit {cfg.max_frame_age_s} s)"
        estimate = keys.read(bb, keys.ESTIMATE)
        if estimate is not None and not estimate.is_finite():
            return "non-finite fabric estimate"
        age = keys.read(bb, keys.ESTIMATE_AGE, 0.0)
        if not age <= cfg.max_estimate_age_s:
            return f"fabric estimate {age:.2f} s old (limit {cfg.max_estimate_age_s} s)"
        return ""
