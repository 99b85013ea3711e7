"""Tracking the panel through the pads' grasp: the mesh moves with both pads while they press.

While both pads press a flat panel onto the table (``F_z`` of each at least ``grasp_force_n``,
the last estimate's ``Φ`` at least ``min_flatness``) and keep their distance (within
``max_span_change_m``: they hold the fabric rather than slide over it or stretch it), the panel
moves with them as one planar rigid body. :class:`GraspTracker` wraps a
fabric-state estimator: from one estimate to the next under such a grasp it predicts the mesh by
the planar rigid motion of the two pads (the turn of the line between them and the shift of
their midpoint) and corrects the prediction by ``measurement_gain`` of its difference to the new
measurement. The arms hide up to a third of the panel from the camera while they press, and a
measurement then drifts with the pads' configuration; the grasp's kinematics do not. Without a
grasp, the measurement passes unchanged.

This is beyond the method, which takes every estimate as it comes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hardware.interfaces import DualArmState, RgbdFrame
from perception.estimator import FabricEstimate, FabricStateEstimator
from perception.metrics import DEFAULT_FLATNESS_TOLERANCE_M


@dataclass(frozen=True)
class GraspTrackingConfig:
    """Settings of :class:`GraspTracker`.

    Attributes:
        grasp_force_n: both pads' ``F_z`` of a grasp, N.
        measurement_gain: share of the difference between the measurement and the grasp's
            prediction taken into each estimate under a grasp, [0, 1] (1: the measurement alone,
            as without tracking; 0: the pads' motion alone).
        min_flatness: the last estimate's ``Φ`` below which nothing is tracked (a wrinkled
            panel does not move as one body).
        max_span_change_m: the most the distance between the pads may change from one estimate
            to the next for the panel to move with them, m.
    """

    grasp_force_n: float = 2.0
    measurement_gain: float = 0.05
    min_flatness: float = 0.9
    max_span_change_m: float = 0.005

    def __post_init__(self) -> None:
        if not (np.isfinite(self.grasp_force_n) and self.grasp_force_n > 0.0):
            raise ValueError(f"grasp_force_n must be finite and > 0, got {self.grasp_force_n}")
        if not 0.0 <= self.measurement_gain <= 1.0:
            raise ValueError(f"measurement_gain must lie in [0, 1], got {self.measurement_gain}")
        if not 0.0 <= self.min_flatness <= 1.0:
            raise ValueError(f"min_flatness must lie in [0, 1], got {self.min_flatness}")
        if not (np.isfinite(self.max_span_change_m) and self.max_span_change_m >= 0.0):
            raise ValueError(
                f"max_span_change_m must be finite and >= 0, got {self.max_span_change_m}"
            )


def grasped_pads(arms: DualArmState, grasp_force_n: float) -> np.ndarray | None:
    """(2, 2) both pads' x, y when both press with at least ``grasp_force_n``, else None."""
    if min(arms.left.fz, arms.right.fz) < grasp_force_n:
        return None
    return np.stack([arms.left.position[:2], arms.right.position[:2]]).astype(float)


def moved_with_pads(vertices: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """``vertices`` moved by the planar rigid motion taking the pads from ``before`` to ``after``.

    Args:
        vertices: (N, 3) mesh, m.
        before: (2, 2) the pads' x, y at the mesh's time.
        after: (2, 2) the pads' x, y now.
    """
    span_before, span_after = before[1] - before[0], after[1] - after[0]
    turn = np.arctan2(span_after[1], span_after[0]) - np.arctan2(span_before[1], span_before[0])
    cos, sin = np.cos(turn), np.sin(turn)
    offsets = np.asarray(vertices, dtype=float)[:, :2] - before.mean(axis=0)
    moved = np.array(vertices, dtype=float)
    moved[:, 0] = cos * offsets[:, 0] - sin * offsets[:, 1] + after.mean(axis=0)[0]
    moved[:, 1] = sin * offsets[:, 0] + cos * offsets[:, 1] + after.mean(axis=0)[1]
    return moved


class GraspTracker:
    """A fabric-state estimator whose estimates follow the pads' grasp (see the module).

    Implements :class:`~perception.estimator.FabricStateEstimator`.

    Args:
        estimator: the estimator whose estimates are the measurements.
        config: the grasp force and the measurement's gain.
        flatness_tolerance_m: height tolerance of the flatness ``Φ`` of a tracked estimate.
    """

    def __init__(
        self,
        estimator: FabricStateEstimator,
        config: GraspTrackingConfig | None = None,
        flatness_tolerance_m: float = DEFAULT_FLATNESS_TOLERANCE_M,
    ) -> None:
        self.estimator = estimator
        self.config = config or GraspTrackingConfig()
        self.flatness_tolerance_m = flatness_tolerance_m
        self._last: FabricEstimate | None = None
        self._pads: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the tracked mesh and reset the wrapped estimator."""
        self.estimator.reset()
        self._last = self._pads = None

    def estimate(
        self, frame: RgbdFrame, arms: DualArmState, time: float, target: np.ndarray
    ) -> FabricEstimate | None:
        """The measurement, or under a grasp that held since the last one, the tracked mesh."""
        measured = self.estimator.estimate(frame, arms, time, target)
        if measured is None:
            return None
        pads = grasped_pads(arms, self.config.grasp_force_n)
        last, last_pads = self._last, self._pads
        self._pads = pads
        if not self._holds(last, last_pads, pads):
            self._last = measured
            return measured
        predicted = moved_with_pads(last.vertices, last_pads, pads)
        vertices = predicted + self.config.measurement_gain * (measured.vertices - predicted)
        self._last = FabricEstimate.from_vertices(
            vertices,
            target,
            measured.timestamp,
            measured.occlusion_fraction,
            self.flatness_tolerance_m,
        )
        return self._last

    def _holds(
        self, last: FabricEstimate | None, before: np.ndarray | None, after: np.ndarray | None
    ) -> bool:
        """Whether the pads held a flat panel from the last estimate to this one."""
        if last is None or before is None or after is None:
            return False
        span_change = abs(
            np.linalg.norm(after[1] - after[0]) - np.linalg.norm(before[1] - before[0])
        )
        return last.flatness >= self.config.min_flatness and (
            span_change <= self.config.max_span_change_m
        )
