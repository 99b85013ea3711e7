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
asked for, not on how often it was asked before. It never looks at the camera's frames.

Every estimator choice takes ``faults`` (:mod:`perception.estimator_faults`): injected errors and
garbage estimates, for testing that the runtime survives them (:class:`FaultyEstimator`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import draccus
import numpy as np

from hardware.interfaces import DualArmState, RgbdFrame
from perception.estimator_faults import (
    EstimatorFaultConfig,
    EstimatorGarbage,
    EstimatorRaises,
    InjectedEstimatorError,
)
from perception.metrics import (
    DEFAULT_FLATNESS_TOLERANCE_M,
    PlanarPoseError,
    alignment_errors,
    flatness,
    planar_pose_error,
)
from perception.template import TemplateMesh

_TIME_QUANTUM_S = 1e-6  # sim times closer than this seed the same noise and garbage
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

    def against(self, target: np.ndarray) -> FabricEstimate:
        """The same observation with its errors and pose measured against another target."""
        errors = alignment_errors(self.vertices, target)
        return FabricEstimate(
            vertices=self.vertices,
            errors=errors,
            mean_error=errors.mean(axis=0),
            flatness=self.flatness,
            pose_error=planar_pose_error(self.vertices, target),
            occlusion_fraction=self.occlusion_fraction,
            timestamp=self.timestamp,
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
    """Estimates the fabric state from what the robot observes, against the task's target."""

    def reset(self) -> None:
        """Forget everything from earlier calls (start of an episode)."""

    def estimate(
        self, frame: RgbdFrame, arms: DualArmState, time: float, target: np.ndarray
    ) -> FabricEstimate | None:
        """The estimate for the observation at ``time``.

        Args:
            frame: the latest RGB-D frame.
            arms: the latest state of both arms (their pads occlude the fabric).
            time: current time, s (sim time in simulation).
            target: (N, 3) target mesh ``V*`` the estimate's errors are measured against.

        Returns:
            A new estimate, or None when this call yields none (a dropped update, or no
            observation old enough yet under latency); the caller keeps the previous one.
        """


@runtime_checkable
class EstimateSource(Protocol):
    """The latest fabric estimate, made at the estimator's own rate (what the tree reads).

    The runtime provides one: in simulation it runs the estimator in sim time, deterministically;
    on a real cell on its own thread, so that reading never waits for the estimator.
    """

    def reset(self) -> None:
        """Forget the latest estimate (start of an episode, or a new target)."""

    def update(
        self, frame: RgbdFrame, arms: DualArmState, now: float, target: np.ndarray
    ) -> FabricEstimate | None:
        """Offer the newest observation; the latest estimate against ``target``, None before one.

        Args:
            frame: the newest RGB-D frame.
            arms: the newest state of both arms.
            now: current time, s.
            target: (N, 3) target mesh ``V*``.
        """


@dataclass(frozen=True)
class EstimatorContext:
    """What building an estimator needs besides its own config.

    Attributes:
        template: the panel's template mesh.
        pad_radius_m: radius of the cell's pads seen from above, m (segmenters mask them out).
        seed: the episode's seed (for estimators with noise).
        truth: the true mesh, offered only by a simulated cell (None on a real one).
    """

    template: TemplateMesh
    pad_radius_m: float
    seed: int = 0
    truth: Callable[[], np.ndarray] | None = None


@dataclass(frozen=True)
class EstimatorConfig(draccus.ChoiceRegistry):
    """Base of the estimator choices; ``type`` in the config names the registered kind.

    Attributes:
        faults: faults to inject into the estimator (:mod:`perception.estimator_faults`); none
            by default. A choice's :meth:`build` passes its estimator through
            :meth:`with_faults`.
    """

    faults: list[EstimatorFaultConfig] = field(default_factory=list)

    def build(self, context: EstimatorContext) -> FabricStateEstimator:
        """The estimator this config describes, for ``context``'s panel and cell."""
        raise NotImplementedError(f"{type(self).__name__} does not implement build()")

    def with_faults(
        self, estimator: FabricStateEstimator, context: EstimatorContext
    ) -> FabricStateEstimator:
        """``estimator`` behind :attr:`faults` (itself when there are none)."""
        if not self.faults:
            return estimator
        return FaultyEstimator(estimator, self.faults, context.seed)


@EstimatorConfig.register_subclass("oracle")
@dataclass(frozen=True)
class OracleConfig(EstimatorConfig):
    """The oracle (the simulator's true mesh), with its degradation model.

    Attributes:
        noise_std_m: standard deviation of the Gaussian noise on each vertex coordinate, m.
        drop_probability: probability that a call yields no estimate, [0, 1).
        latency_s: age of the observation an estimate describes, s.
        pad_radius_m: vertices within this xy distance of a pad count as occluded, m.
        flatness_tolerance_m: height tolerance of the flatness ``Φ``, m.
    """

    noise_std_m: float = 0.0
    drop_probability: float = 0.0
    latency_s: float = 0.0
    pad_radius_m: float = 0.04
    flatness_tolerance_m: float = DEFAULT_FLATNESS_TOLERANCE_M

    def __post_init__(self) -> None:
        for name in ("noise_std_m", "latency_s", "pad_radius_m", "flatness_tolerance_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not 0.0 <= self.drop_probability < 1.0:
            raise ValueError(f"drop_probability must lie in [0, 1), got {self.drop_probability}")

    def build(self, context: EstimatorContext) -> OracleEstimator:  # noqa: D102
        if context.truth is None:
            raise ValueError(
                "estimator.type oracle needs the ground truth of a simulated cell; this cell has "
                "none (use estimator.type learned)"
            )
        return self.with_faults(OracleEstimator(context.truth, self, context.seed), context)


class OracleEstimator:
    """The true mesh, optionally degraded; implements :class:`FabricStateEstimator`.

    Args:
        truth: returns the current true (N, 3) mesh in Σw.
        config: degradation and occlusion model.
        seed: seed of the noise and the drops.
    """

    def __init__(
        self, truth: Callable[[], np.ndarray], config: OracleConfig | None = None, seed: int = 0
    ) -> None:
        self.truth = truth
        self.config = config or OracleConfig()
        self.seed = int(seed)
        self._observations: deque[tuple[float, np.ndarray]] = deque()

    def reset(self) -> None:  # noqa: D102
        self._observations.clear()

    def estimate(  # noqa: D102
        self, frame: RgbdFrame, arms: DualArmState, time: float, target: np.ndarray
    ) -> FabricEstimate | None:
        cfg = self.config
        vertices = np.array(self.truth(), dtype=float)
        target = np.asarray(target, dtype=float)
        if vertices.shape != target.shape:
            raise ValueError(f"true mesh has shape {vertices.shape}, the target {target.shape}")
        self._observations.append((float(time), vertices))
        observed_until = time - cfg.latency_s + _TIME_EPSILON_S
        while len(self._observations) > 1 and self._observations[1][0] <= observed_until:
            self._observations.popleft()
        observed_at, observed = self._observations[0]
        if observed_at > observed_until:
            return None
        rng = np.random.default_rng((self.seed, round(time / _TIME_QUANTUM_S)))
        if rng.random() < cfg.drop_probability:
            return None
        if cfg.noise_std_m > 0:
            observed = observed + rng.normal(0.0, cfg.noise_std_m, observed.shape)
        return FabricEstimate.from_vertices(
            observed,
            target,
            observed_at,
            occlusion_fraction(observed, arms, cfg.pad_radius_m),
            cfg.flatness_tolerance_m,
        )


class FaultyEstimator:
    """An estimator behind injected faults; implements :class:`FabricStateEstimator`.

    Outside every fault's window it is the wrapped estimator. A ``raise`` fault raises
    :class:`~perception.estimator_faults.InjectedEstimatorError` instead of asking it; a
    ``garbage`` fault replaces the mesh of what it returns (nothing when it returns nothing) and
    measures everything derived from the mesh again.

    Args:
        estimator: the wrapped estimator.
        faults: the faults.
        seed: seed of the random garbage, drawn per ``(seed, fault, time)``.
    """

    def __init__(
        self, estimator: FabricStateEstimator, faults: Sequence[EstimatorFaultConfig], seed: int
    ) -> None:
        self.estimator = estimator
        self.faults = tuple(faults)
        self.seed = int(seed)

    def reset(self) -> None:  # noqa: D102
        self.estimator.reset()

    def estimate(  # noqa: D102
        self, frame: RgbdFrame, arms: DualArmState, time: float, target: np.ndarray
    ) -> FabricEstimate | None:
        active = [(i, fault) for i, fault in enumerate(self.faults) if fault.active(time)]
        if any(isinstance(fault, EstimatorRaises) for _, fault in active):
            raise InjectedEstimatorError(f"injected estimator fault at t={time:.2f} s")
        estimate = self.estimator.estimate(frame, arms, time, target)
        for index, fault in active:
            if estimate is not None and isinstance(fault, EstimatorGarbage):
                rng = np.random.default_rng((self.seed, index, round(time / _TIME_QUANTUM_S)))
                vertices = fault.mesh(len(estimate.vertices), rng)
                estimate = replace(estimate, vertices=vertices, flatness=flatness(vertices))
                estimate = estimate.against(target)
        return estimate


def occlusion_fraction(vertices: np.ndarray, arms: DualArmState, pad_radius_m: float) -> float:
    """Fraction of the vertices within ``pad_radius_m`` (in xy) of either pad."""
    xy = np.asarray(vertices, dtype=float)[:, :2]
    pads = np.stack([arms.left.position[:2], arms.right.position[:2]])
    distances = np.linalg.norm(xy[:, None, :] - pads[None, :, :], axis=2)
    return float(np.mean(np.any(distances <= pad_radius_m, axis=1)))
