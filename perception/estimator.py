"""The fabric-state estimator: the interface the tree uses, and the oracle that stands in for it.

A :class:`FabricStateEstimator` turns the latest RGB-D frame and arm states into a
:class:`FabricEstimate`: the predicted mesh ``V̂`` in the template's vertex order and what the
policy derives from it against the target ``V*`` (per-vertex errors ``E_t``, mean error ``ē``,
flatness ``Φ``, planar pose error ``ē^p``), the fraction of the panel the pads occlude, and the
time the estimate describes. The learned estimator (segmentation, GAT, refinement) implements
the same interface.

:class:`OracleEstimator` reads the true mesh through a callable (in simulation the app passes
the world's ground truth, so perception never imports the simulator) and can degrade it to
stand in for a learned estimator: Gaussian per-vertex noise, dropped updates and a latency. Its
randomness is seeded by ``(seed, sim time)``, so an estimate depends only on the time it is
asked for, not on how often it was asked before.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from hardware.interfaces import DualArmState, RgbdFrame
from perception.metrics import (
    DEFAULT_FLATNESS_TOLERANCE_M,
    PlanarPoseError,
    alignment_errors,
    flatness,
    planar_pose_error,
)

_TIME_QUANTUM_S = 1e-6  # sim times closer than this seed the same noise
_TIME_EPSILON_S = 1e-9


@dataclass(frozen=True)
class FabricEstimate:
    """One estimate of the fabric state, relative to the target.

    Attributes:
        vertices: (N, 3) predicted mesh ``V̂`` in Σw, m.
        errors: (N, 3) per-vertex alignment errors ``E_t = V̂ - V*``, m.
        mean_error: (3,) mean alignment error ``ē``, m.
        flatness: ``Φ`` in [0, 1].
        pose_error: planar pose ``ē^p`` of ``V̂`` relative to ``V*``.
        occlusion_fraction: fraction of the vertices the pads hide from the camera, [0, 1].
        timestamp: time of the observation the estimate describes, s.
    """

    vertices: np.ndarray
    errors: np.ndarray
    mean_error: np.ndarray
    flatness: float
    pose_error: PlanarPoseError
    occlusion_fraction: float
    timestamp: float

    @property
    def mean_error_norm(self) -> float:
        """``‖ē‖`` in metres."""
        return float(np.linalg.norm(self.mean_error))

    def age(self, now: float) -> float:
        """Seconds between the observation and ``now``."""
        return now - self.timestamp

    def is_finite(self) -> bool:
        """Whether every number in the estimate is finite."""
        scalars = [self.flatness, self.occlusion_fraction, self.timestamp]
        scalars += self.pose_error.as_vector().tolist()
        return bool(
            np.all(np.isfinite(self.vertices))
            and np.all(np.isfinite(self.mean_error))
            and np.all(np.isfinite(scalars))
        )

    @classmethod
    def from_vertices(
        cls,
        vertices: np.ndarray,
        target: np.ndarray,
        timestamp: float,
        occlusion_fraction: float = 0.0,
        flatness_tolerance_m: float = DEFAULT_FLATNESS_TOLERANCE_M,
    ) -> FabricEstimate:
        """Derive the estimate's quantities from a predicted mesh and the target."""
        vertices = np.asarray(vertices, dtype=float)
        errors = alignment_errors(vertices, target)
        return cls(
            vertices=vertices,
            errors=errors,
            mean_error=errors.mean(axis=0),
            flatness=flatness(vertices, flatness_tolerance_m),
            pose_error=planar_pose_error(vertices, target),
            occlusion_fraction=float(occlusion_fraction),
            timestamp=float(timestamp),
        )


@runtime_checkable
class FabricStateEstimator(Protocol):
    """Estimates the fabric state from what the robot observes.

    Attributes:
        target: (N, 3) target mesh ``V*`` the estimates' errors are measured against.
    """

    target: np.ndarray

    def reset(self) -> None:
        """Forget everything from earlier calls (start of an episode)."""

    def estimate(self, frame: RgbdFrame, arms: DualArmState, time: float) -> FabricEstimate | None:
        """The estimate for the observation at ``time``.

        Args:
            frame: the latest RGB-D frame.
            arms: the latest state of both arms (their pads occlude the fabric).
            time: current time, s (sim time in simulation).

        Returns:
            A new estimate, or None when this call yields none (a dropped update, or no
            observation old enough yet under latency); the caller keeps the previous one.
        """


@dataclass(frozen=True)
class OracleConfig:
    """Degradation and occlusion model of :class:`OracleEstimator`.

    Attributes:
        noise_std_m: standard deviation of the Gaussian noise on each vertex coordinate, m.
        drop_probability: probability that a call yields no estimate, [0, 1).
        latency_s: age of the observation an estimate describes, s.
        pad_radius_m: radius of a pad seen from above; vertices under a pad count as occluded.
        flatness_tolerance_m: height tolerance of the flatness ``Φ``, m.
        seed: seed of the noise and the drops.
    """

    noise_std_m: float = 0.0
    drop_probability: float = 0.0
    latency_s: float = 0.0
    pad_radius_m: float = 0.04
    flatness_tolerance_m: float = DEFAULT_FLATNESS_TOLERANCE_M
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("noise_std_m", "latency_s", "pad_radius_m", "flatness_tolerance_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not 0.0 <= self.drop_probability < 1.0:
            raise ValueError(f"drop_probability must lie in [0, 1), got {self.drop_probability}")


class OracleEstimator:
    """The true mesh, optionally degraded; implements :class:`FabricStateEstimator`.

    Args:
        truth: returns the current true (N, 3) mesh in Σw.
        target: (N, 3) target mesh ``V*``.
        config: degradation and occlusion model.
    """

    def __init__(
        self,
        truth: Callable[[], np.ndarray],
        target: np.ndarray,
        config: OracleConfig | None = None,
    ) -> None:
        self.truth = truth
        self.target = np.asarray(target, dtype=float)
        self.config = config or OracleConfig()
        self._observations: deque[tuple[float, np.ndarray]] = deque()

    def reset(self) -> None:  # noqa: D102
        self._observations.clear()

    def estimate(  # noqa: D102
        self, frame: RgbdFrame, arms: DualArmState, time: float
    ) -> FabricEstimate | None:
        cfg = self.config
        vertices = np.array(self.truth(), dtype=float)
        if vertices.shape != self.target.shape:
            raise ValueError(
                f"true mesh has shape {vertices.shape}, the target {self.target.shape}"
            )
        self._observations.append((float(time), vertices))
        observed_until = time - cfg.latency_s + _TIME_EPSILON_S
        while len(self._observations) > 1 and self._observations[1][0] <= observed_until:
            self._observations.popleft()
        observed_at, observed = self._observations[0]
        if observed_at > observed_until:
            return None
        rng = np.random.default_rng((cfg.seed, round(time / _TIME_QUANTUM_S)))
        if rng.random() < cfg.drop_probability:
            return None
        if cfg.noise_std_m > 0:
            observed = observed + rng.normal(0.0, cfg.noise_std_m, observed.shape)
        return FabricEstimate.from_vertices(
            observed,
            self.target,
            observed_at,
            occlusion_fraction(observed, arms, cfg.pad_radius_m),
            cfg.flatness_tolerance_m,
        )


def occlusion_fraction(vertices: np.ndarray, arms: DualArmState, pad_radius_m: float) -> float:
    """Fraction of the vertices within ``pad_radius_m`` (in xy) of either pad."""
    xy = np.asarray(vertices, dtype=float)[:, :2]
    pads = np.stack([arms.left.position[:2], arms.right.position[:2]])
    distances = np.linalg.norm(xy[:, None, :] - pads[None, :, :], axis=2)
    return float(np.mean(np.any(distances <= pad_radius_m, axis=1)))
