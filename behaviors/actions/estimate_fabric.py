"""Leaf ``EstimateFabric`` (in ``Sense2BB``): the camera frame and the latest fabric estimate."""

from __future__ import annotations

import py_trees

from behaviors import keys
from hardware.interfaces import RgbdCamera
from perception.estimator import EstimateSource

Status = py_trees.common.Status


class EstimateFabric(py_trees.behaviour.Behaviour):
    """Read the camera every tick and offer the frame to the estimate source.

    The source (provided by the runtime) runs the estimator at its own rate, against the task's
    target, and hands back the latest estimate; a call that yields nothing new keeps the previous
    one, which then ages. A camera read that raises keeps the last frame, which ages until the
    Safety branch's frame-age limit stops the robot. Always SUCCESS.

    Blackboard: reads ``/time/now``, ``/arms/state``, ``/task/target``; writes
    ``/camera/frame``, ``/fabric/estimate``, ``/fabric/estimate_age``.

    Setup keyword arguments:
        camera: the :class:`~hardware.interfaces.RgbdCamera`.
        estimates: the :class:`~perception.estimator.EstimateSource`.

    Args:
        name: the node's name.
    """

    def __init__(self, name: str = "EstimateFabric") -> None:
        super().__init__(name)
        self.camera: RgbdCamera | None = None
        self.estimates: EstimateSource | None = None
        self.estimate = None
        self.frame = None
        self.first_tick: float | None = None
        self.blackboard = keys.attach(
            self,
            reads=(keys.TIME, keys.ARMS, keys.TARGET),
            writes=(keys.FRAME, keys.ESTIMATE, keys.ESTIMATE_AGE),
        )

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.camera = kwargs["camera"]
        self.estimates = kwargs["estimates"]
        self.estimates.reset()
        keys.write(self.blackboard, keys.ESTIMATE, None)

    def update(self) -> Status:  # noqa: D102
        now = keys.read(self.blackboard, keys.TIME)
        failure = ""
        try:
            self.frame = self.camera.read()
        except Exception as error:  # the Safety branch judges the ageing frame
            failure = f"; camera read failed ({type(error).__name__}: {error})"
        frame = self.frame
        keys.write(self.blackboard, keys.FRAME, frame)
        if self.first_tick is None:
            self.first_tick = now
        if frame is None:  # no frame has ever arrived: nothing to estimate from
            latest = self.estimate
        else:
            latest = self.estimates.update(
                frame,
                keys.read(self.blackboard, keys.ARMS),
                now,
                keys.read(self.blackboard, keys.TARGET),
            )
        fresh = latest is not None and latest is not self.estimate
        self.estimate = latest
        keys.write(self.blackboard, keys.ESTIMATE, latest)
        since = self.first_tick if latest is None else latest.timestamp
        age = now - since
        keys.write(self.blackboard, keys.ESTIMATE_AGE, age)
        if latest is None:
            self.feedback_message = f"no estimate yet ({age:.2f} s){failure}"
        else:
            self.feedback_message = (
                f"{'estimated' if fresh else 'kept'}: Φ={latest.flatness:.3f}, "
                f"‖ē‖={latest.mean_error_norm:.4f} m, age {age:.2f} s{failure}"
            )
        return Status.SUCCESS
