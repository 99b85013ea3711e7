"""The learned estimator's config choice (``estimator.type: learned``), kept apart from the model.

Importing this module registers the choice without importing torch; :meth:`LearnedEstimatorConfig.
build` imports the model's module (:mod:`perception.learned_estimator`) only when a run needs it.
That module imports :class:`~perception.learned_estimator_settings.LearnedEstimatorSettings`,
never this one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from perception.estimator import EstimatorConfig, EstimatorContext, FabricStateEstimator
from perception.grasp_tracking import GraspTracker
from perception.learned_estimator_settings import LearnedEstimatorSettings
from perception.segmenter_config import GeometricSegmenterChoice, SegmenterConfig


@EstimatorConfig.register_subclass("learned")
@dataclass(frozen=True)
class LearnedEstimatorConfig(LearnedEstimatorSettings, EstimatorConfig):
    """The learned estimator: its checkpoint, segmenter and settings (see the settings' attributes).

    Attributes:
        checkpoint: the MeshGAT checkpoint (``.safetensors`` from ``rtff train-gat``); the
            application fills in the shipped one when it is None.
        segmenter: the fabric segmenter (:mod:`perception.segmenter_config`): ``geometric`` by
            default, or ``sam2`` prompted by it.
    """

    checkpoint: Path | None = None
    segmenter: SegmenterConfig = field(default_factory=GeometricSegmenterChoice)

    def build(self, context: EstimatorContext) -> FabricStateEstimator:
        """The estimator of ``checkpoint``; its segmenter removes round pads of the cell's radius.

        Raises:
            ValueError: no checkpoint (of the estimator or of a SAM2 segmenter) is set.
            FileNotFoundError: the SAM2 segmenter's checkpoint does not exist.
            perception.segmentation.Sam2UnavailableError: SAM2 is chosen and ``sam2`` is not
                installed.
            perception.gat.CheckpointError: the checkpoint is missing, corrupt or mismatched.
        """
        if self.checkpoint is None:
            raise ValueError("estimator.checkpoint must name a MeshGAT .safetensors file")
        from perception.learned_estimator import load_learned_estimator  # torch: only when built

        segmenter = self.segmenter.build(context.pad_radius_m)
        estimator = load_learned_estimator(self.checkpoint, context.template, segmenter, self)
        if self.tracking is not None:
            estimator = GraspTracker(estimator, self.tracking, self.flatness_tolerance_m)
        return self.with_faults(estimator, context)
