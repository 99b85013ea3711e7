"""The learned fabric-state estimator: segmentation → ``Q^SEG`` → ``D^SEG`` → MeshGAT → refinement.

:class:`LearnedEstimator` implements :class:`~perception.estimator.FabricStateEstimator` on what
a robot observes (section III-C.1 of the method):

1. a :class:`~perception.segmentation.Segmenter` masks the fabric in the RGB-D frame (removing
   the pads at the arms' poses);
2. :func:`~perception.pointcloud.segmented_cloud` back-projects, denoises, down-samples and
   centralises the fabric's points into ``Q^SEG``;
3. :func:`~perception.rasterize.rasterize_points` renders the height image ``D^SEG`` with the
   geometry the model was trained on;
4. :class:`~perception.gat.MeshGAT` predicts ``M̂^GAT`` in the local frame;
5. where ``M̂^GAT`` is nearly flat, :class:`~perception.planar_registration.PlanarRegistration`
   registers the flat template to the mask's silhouette on the table; an accepted registration
   is the estimate (beyond the method: it makes a flat panel's pose sub-millimetre);
6. otherwise :class:`~perception.refine.MeshRefiner` adds the residual ``δM̂`` against
   ``Q^SEG``;
7. the mesh goes back to Σw, and the errors, flatness and pose against the target follow
   (:meth:`~perception.estimator.FabricEstimate.from_vertices`), with the fraction of vertices
   under the pads as the occlusion fraction (as for the oracle).

A frame whose mask leaves too few points yields None (the caller keeps the last estimate).
:func:`load_learned_estimator` builds one from a checkpoint and raises
:class:`~perception.gat.CheckpointError` for a missing, corrupt or mismatched one.
"""

from __future__ import annotations

import time as clock
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import ThreadpoolController

from hardware.interfaces import DualArmState, RgbdFrame
from perception.estimator import FabricEstimate, occlusion_fraction
from perception.gat import CheckpointError, MeshGAT, load_checkpoint
from perception.learned_estimator_settings import LearnedEstimatorSettings
from perception.metrics import flatness
from perception.planar_registration import PlanarRegistration, RegistrationResult
from perception.pointcloud import EmptyCloudError, segmented_cloud
from perception.rasterize import RasterConfig, rasterize_points
from perception.refine import MeshRefiner
from perception.segmentation import GeometricSegmenter, Segmenter
from perception.template import TemplateMesh

STAGES = ("segmentation", "point_cloud", "rasterisation", "gat", "registration", "refinement")


@dataclass(frozen=True)
class StageTimes:
    """Seconds spent in each stage of one estimate (:data:`STAGES`)."""

    segmentation: float = 0.0
    point_cloud: float = 0.0
    rasterisation: float = 0.0
    gat: float = 0.0
    registration: float = 0.0
    refinement: float = 0.0

    @property
    def total(self) -> float:
        """Seconds of the whole pipeline."""
        return sum(getattr(self, name) for name in STAGES)


class LearnedEstimator:
    """The learned estimator; implements :class:`~perception.estimator.FabricStateEstimator`.

    Args:
        model: the trained mesh predictor (its template is that of ``template``).
        template: the panel template (edges and rest lengths for the refinement).
        raster: the image geometry the model was trained on.
        segmenter: the fabric segmenter (default: :class:`GeometricSegmenter`).
        config: the other settings.
    """

    def __init__(
        self,
        model: MeshGAT,
        template: TemplateMesh,
        raster: RasterConfig,
        segmenter: Segmenter | None = None,
        config: LearnedEstimatorSettings | None = None,
    ) -> None:
        self.config = config or LearnedEstimatorSettings()
        self.n_vertices = template.n_vertices
        if model.n_vertices != template.n_vertices:
            raise ValueError(
                f"model has {model.n_vertices} vertices, the template {template.n_vertices}"
            )
        if (raster.resolution, raster.extent_m) != (
            model.config.image_size,
            model.config.extent_m,
        ):
            raise ValueError(
                f"raster {raster.resolution} px over {raster.extent_m} m does not match the "
                f"model's {model.config.image_size} px over {model.config.extent_m} m"
            )
        self.model = model.eval()
        self.raster = raster
        self.segmenter = segmenter or GeometricSegmenter()
        self.refiner = MeshRefiner(template, self.config.refine)
        self.registration = (
            None
            if self.config.registration is None
            else PlanarRegistration(template, self.config.registration, self.config.pad_radius_m)
        )
        self.last_times = StageTimes()
        self.last_registration: RegistrationResult | None = None
        self._thread_pools = ThreadpoolController()

    def reset(self) -> None:
        """Nothing carries over between frames; kept for the interface."""
        self.last_times = StageTimes()
        self.last_registration = None

    def estimate(
        self, frame: RgbdFrame, arms: DualArmState, time: float, target: np.ndarray
    ) -> FabricEstimate | None:
        """The estimate of ``frame``, or None when the mask leaves too few fabric points.

        Args:
            frame: the latest RGB-D frame.
            arms: both arms' states (their pads are removed from the mask).
            time: current time, s; the estimate describes the frame's capture time.
            target: (N, 3) target mesh ``V*`` in Σw.
        """
        target = np.asarray(target, dtype=float)
        if target.shape != (self.n_vertices, 3):
            raise ValueError(
                f"target must be ({self.n_vertices}, 3) for this template, got {target.shape}"
            )
        with self._thread_limits():
            vertices = self._predict(frame, arms)
        if vertices is None:
            return None
        return FabricEstimate.from_vertices(
            vertices,
            target,
            float(frame.timestamp),
            occlusion_fraction(vertices, arms, self.config.pad_radius_m),
            self.config.flatness_tolerance_m,
        )

    def _predict(self, frame: RgbdFrame, arms: DualArmState) -> np.ndarray | None:
        """The (N, 3) mesh in Σw, timing every stage into ``last_times``; None without a cloud."""
        marks = [clock.perf_counter()]
        mask = self.segmenter.segment(frame, [arms.left, arms.right])
        marks.append(clock.perf_counter())
        try:
            cloud = segmented_cloud(frame, mask, self.config.cloud)
        except EmptyCloudError:
            return None
        marks.append(clock.perf_counter())
        image = rasterize_points(cloud.points, self.raster)
        marks.append(clock.perf_counter())
        predicted = self.model.predict(image)
        marks.append(clock.perf_counter())
        vertices = cloud.centralisation.to_world(predicted)
        registered = self._registered(frame, mask, vertices, arms)
        marks.append(clock.perf_counter())
        if registered is None and self.config.refine.steps > 0:
            vertices = cloud.centralisation.to_world(
                self.refiner.refine_vertices(predicted, cloud.points)
            )
        marks.append(clock.perf_counter())
        self.last_times = StageTimes(*np.diff(marks))
        return vertices if registered is None else registered

    def _registered(
        self,
        frame: RgbdFrame,
        mask: np.ndarray,
        vertices: np.ndarray,
        arms: DualArmState,
    ) -> np.ndarray | None:
        """The flat template registered to the mask where the network's mesh is flat enough."""
        self.last_registration = None
        registration = self.registration
        if registration is None:
            return None
        if flatness(vertices, self.config.flatness_tolerance_m) < registration.config.min_flatness:
            return None
        self.last_registration = registration.register(
            frame, mask, vertices, [arms.left, arms.right]
        )
        if not self.last_registration.accepted:
            return None
        return registration.flat_vertices(
            self.last_registration.pose, vertices, self.config.flatness_tolerance_m
        )

    @contextmanager
    def _thread_limits(self) -> Iterator[None]:
        """BLAS and torch held to ``config.blas_threads`` and ``config.torch_threads``."""
        config = self.config
        torch_threads = torch.get_num_threads()
        if config.torch_threads is not None:
            torch.set_num_threads(config.torch_threads)
        try:
            if config.blas_threads is None:
                yield
            else:
                with self._thread_pools.limit(limits=config.blas_threads, user_api="blas"):
                    yield
        finally:
            torch.set_num_threads(torch_threads)


def checkpoint_raster(card: dict, model: MeshGAT) -> RasterConfig:
    """The image geometry of a checkpoint: its card's ``raster``, else the model's size."""
    stored = card.get("raster")
    if stored is None:
        return RasterConfig(resolution=model.config.image_size, extent_m=model.config.extent_m)
    try:
        return RasterConfig(**stored)
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"the checkpoint's raster config is invalid: {error}") from error


def load_learned_estimator(
    checkpoint_path: str | Path,
    template: TemplateMesh,
    segmenter: Segmenter | None = None,
    config: LearnedEstimatorSettings | None = None,
    device: str | torch.device = "cpu",
) -> LearnedEstimator:
    """A :class:`LearnedEstimator` from a MeshGAT checkpoint.

    Args:
        checkpoint_path: a ``.safetensors`` file written by ``rtff train-gat``.
        template: the panel template the checkpoint was trained for.
        segmenter: the fabric segmenter (default: :class:`GeometricSegmenter`).
        config: the other settings.
        device: where the model runs.

    Raises:
        perception.gat.CheckpointError: the checkpoint is missing, corrupt, not a MeshGAT
            checkpoint, or made for another template.
    """
    model, card = load_checkpoint(checkpoint_path, template, device)
    return LearnedEstimator(model, template, checkpoint_raster(card, model), segmenter, config)
