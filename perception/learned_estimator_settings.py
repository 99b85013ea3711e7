"""Settings of the learned estimator besides its model (no torch: cheap to import)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from perception.grasp_tracking import GraspTrackingConfig
from perception.metrics import DEFAULT_FLATNESS_TOLERANCE_M
from perception.planar_registration import PlanarRegistrationConfig
from perception.pointcloud import CloudConfig
from perception.refine import RefineConfig


@dataclass(frozen=True)
class LearnedEstimatorSettings:
    """How :class:`~perception.learned_estimator.LearnedEstimator` runs, besides the model.

    Attributes:
        cloud: how the masked frame becomes ``Q^SEG`` (as for the training data).
        refine: the refinement (``steps=0`` skips it).
        registration: the flat template registered to the silhouette where the network's mesh
            is nearly flat (:class:`~perception.planar_registration.PlanarRegistration`); an
            accepted registration replaces the mesh and its refinement. None: the method's
            estimate (network and refinement) on every frame.
        tracking: follow the pads' grasp between estimates
            (:class:`~perception.grasp_tracking.GraspTracker`); None: every estimate as measured.
        pad_radius_m: vertices within this xy distance of a pad count as occluded, m.
        flatness_tolerance_m: height tolerance of the flatness ``Φ``.
        blas_threads: threads of the BLAS libraries (numpy's, scipy's) while an estimate runs
            (restored after; None leaves them). One by default: the numpy stages make many small
            matrix products, and after each one an idle OpenBLAS thread spins on the other core
            (measured on this 2-core VM: the process used twice the CPU time of the call, and
            torch's second thread could not run beside it).
        torch_threads: torch threads while the model runs (restored after); None (the default)
            leaves torch's setting, all cores unless the caller set it. Measured on this 2-core
            VM with the BLAS libraries held to one thread: GAT stage 13.6 ms on two threads,
            18.4-22.1 ms on one (``python -m benchmarks perception``).
    """

    cloud: CloudConfig = field(default_factory=CloudConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    registration: PlanarRegistrationConfig | None = field(default_factory=PlanarRegistrationConfig)
    tracking: GraspTrackingConfig | None = None
    pad_radius_m: float = 0.04
    flatness_tolerance_m: float = DEFAULT_FLATNESS_TOLERANCE_M
    blas_threads: int | None = 1
    torch_threads: int | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.pad_radius_m) and self.pad_radius_m >= 0.0):
            raise ValueError(f"pad_radius_m must be finite and >= 0, got {self.pad_radius_m}")
        if not self.flatness_tolerance_m > 0.0:
            raise ValueError(f"flatness_tolerance_m must be > 0, got {self.flatness_tolerance_m}")
        for name in ("blas_threads", "torch_threads"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1 or None, got {getattr(self, name)}")
