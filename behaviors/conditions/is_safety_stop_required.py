"""Condition of the ``Safety`` branch: e-stop, hardware fault, force limit, stale sensors."""

from __future__ import annotations

import numpy as np
import py_trees

from behaviors import keys
from behaviors.config import SafetyConfig
from hardware.interfaces import RgbdFrame

_LIMIT_TOLERANCE = 1e-9  # sim time accumulates rounding: an age of 1.0000000000000009 s is 1 s
_FINGERPRINT_STRIDE = 8  # every 8th pixel in each direction: 4800 of a 640 x 480 frame


def _within(value: float, limit: float) -> bool:
    """Whether ``value`` is at most ``limit`` (up to rounding); NaN never is."""
    return value <= limit + _LIMIT_TOLERANCE


def _fingerprint(frame: RgbdFrame) -> bytes:
    """The depth and colour of a strided subsample of ``frame``'s pixels, as bytes."""
    step = _FINGERPRINT_STRIDE
    return frame.depth[::step, ::step].tobytes() + frame.rgb[::step, ::step].tobytes()


class IsSafetyStopRequired:
    """Callable condition for the ``Safety`` EternalGuard; True once any limit is violated.

    A violation latches: the robot stays stopped until the tree is rebuilt (a human must look
    at it). The first violation's reason is written to ``/safety/fault``. Checked, in order:
    the e-stop; the hardware's own fault (a real cell's lost link, a controller's fault code); each
    arm's state (present, finite, not older than ``max_arm_age_s``, contact
    force magnitude, lateral components included, at most ``max_force_n``); the camera frame
    (present, not older than ``max_frame_age_s``, its image not unchanged for longer than
    ``max_frozen_frame_s`` of frame time, judged on a strided subsample of depth and colour);
    the fabric estimate (finite; no older than ``max_estimate_age_s``, or, until the first
    estimate arrives, no later than ``estimate_grace_s`` after the first tick).

    The frozen-image check keeps the subsample of the last frame whose image changed and its
    timestamp, so the condition must be evaluated on every tick (the Safety guard is the first
    child of ``Tasks`` and is).

    Blackboard: reads ``/time/now``, ``/safety/estop``, ``/safety/hardware_fault``,
    ``/arms/state``, ``/camera/frame``, ``/fabric/estimate``, ``/fabric/estimate_age``; writes
    ``/safety/fault``.

    Args:
        config: the limits.
    """

    READS = (
        keys.TIME,
        keys.ESTOP,
        keys.HARDWARE_FAULT,
        keys.ARMS,
        keys.FRAME,
        keys.ESTIMATE,
        keys.ESTIMATE_AGE,
    )

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.fault = ""
        self.image: bytes | None = None
        self.image_since = 0.0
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
        hardware = keys.read(bb, keys.HARDWARE_FAULT, "")
        if hardware:
            return hardware
        arms = keys.read(bb, keys.ARMS)
        if arms is None:
            return "no arm state"
        for side in ("left", "right"):
            arm = arms.side(side)
            if not np.all(np.isfinite(arm.as_vector())):
                return f"non-finite {side} arm state"
            age = now - arm.timestamp
            if not _within(age, cfg.max_arm_age_s):
                return f"{side} arm state {age:.2f} s old (limit {cfg.max_arm_age_s} s)"
            force = float(np.linalg.norm(arm.force))
            if not _within(force, cfg.max_force_n):
                return f"{side} pad force {force:.1f} N over {cfg.max_force_n} N"
        frame = keys.read(bb, keys.FRAME)
        if frame is None:
            return "no camera frame"
        age = now - frame.timestamp
        if not _within(age, cfg.max_frame_age_s):
            return f"camera frame {age:.2f} s old (limit {cfg.max_frame_age_s} s)"
        frozen = self._unchanged_for(frame)
        if not _within(frozen, cfg.max_frozen_frame_s):
            return f"camera image unchanged for {frozen:.2f} s (limit {cfg.max_frozen_frame_s} s)"
        estimate = keys.read(bb, keys.ESTIMATE)
        if estimate is not None and not estimate.is_finite():
            return "non-finite fabric estimate"
        age = keys.read(bb, keys.ESTIMATE_AGE, 0.0)
        if estimate is None and not _within(age, cfg.estimate_grace_s):
            return f"no fabric estimate {age:.2f} s after start (limit {cfg.estimate_grace_s} s)"
        if estimate is not None and not _within(age, cfg.max_estimate_age_s):
            return f"fabric estimate {age:.2f} s old (limit {cfg.max_estimate_age_s} s)"
        return ""

    def _unchanged_for(self, frame: RgbdFrame) -> float:
        """Frame time since the image of ``frame`` was first seen, s."""
        image = _fingerprint(frame)
        if image != self.image:
            self.image, self.image_since = image, frame.timestamp
        return frame.timestamp - self.image_since
