"""Leaf ``EstimateFabric`` (in ``Sense2BB``): camera frame and fabric estimate at its own rate."""

from __future__ import annotations

import math

import py_trees

from behaviors import keys
from hardware.interfaces import RgbdCamera
from perception.estimator import FabricStateEstimator

Status = py_trees.common.Status

_TIME_EPSILON_S = 1e-9


class EstimateFabric(py_trees.behaviour.Behaviour):
    """Read the camera every tick and run the estimator at ``rate_hz`` of tick time.

    The estimator runs on the first tick and then whenever ``1 / rate_hz`` has passed on the
    tick clock since its last due time, so in simulation the schedule depends on sim time only.
    An estimator call that yields nothing (dropped or delayed) keeps the previous estimate,
    which then ages. Always SUCCESS.

    Blackboard: reads ``/time/now``, ``/arms/state``; writes ``/camera/frame``,
    ``/fabric/estimate``, ``/fabric/estimate_age``, ``/task/target``.

    Setup keyword arguments:
        camera: the :class:`~hardware.interfaces.RgbdCamera`.
        estimator: the :class:`~perception.estimator.FabricStateEstimator`.

    Args:
        rate_hz: estimator rate, Hz.
        name: the node's name.
    """

    def __init__(self, rate_hz: float, name: str = "EstimateFabric") -> None:
        super().__init__(name)
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz}")
        self.period = 1.0 / rate_hz
        self.camera: RgbdCamera | None = None
        self.estimator: FabricStateEstimator | None = None
        self.estimate = None
        self.first_tick: float | None = None
        self.next_due: float | None = None
        self.blackboard = keys.attach(
            self,
            reads=(keys.TIME, keys.ARMS),
            writes=(keys.FRAME, keys.ESTIMATE, keys.ESTIMATE_AGE, keys.TARGET),
        )

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.camera = kwargs["camera"]
        self.estimator = kwargs["estimator"]
        self.estimator.reset()
        keys.write(self.blackboard, keys.ESTIMATE, None)
        keys.write(self.blackboard, keys.TARGET, self.estimator.target)

    def update(self) -> Status:  # noqa: D102
        now = keys.read(self.blackboard, keys.TIME)
        frame = self.camera.read()
        keys.write(self.blackboard, keys.FRAME, frame)
        if self.first_tick is None:
            self.first_tick = self.next_due = now
        ran = now >= self.next_due - _TIME_EPSILON_S
        if ran:
            while self.next_due <= now + _TIME_EPSILON_S:
                self.next_due += self.period
            fresh = self.estimator.estimate(frame, keys.read(self.blackboard, keys.ARMS), now)
            if fresh is not None:
                self.estimate = fresh
                keys.write(self.blackboard, keys.ESTIMATE, fresh)
        since = self.first_tick if self.estimate is None else self.estimate.timestamp
        age = now - since
        keys.write(self.blackboard, keys.ESTIMATE_AGE, age)
        if self.estimate is None:
            self.feedback_message = f"no estimate yet ({age:.2f} s)"
        else:
            self.feedback_message = (
                f"{'estimated' if ran else 'kept'}: Φ={self.estimate.flatness:.3f}, "
                f"‖ē‖={self.estimate.mean_error_norm:.4f} m, age {age:.2f} s"
            )
        return Status.SUCCESS
