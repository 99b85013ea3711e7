"""The learned estimator's segmenter choice (``estimator.segmenter.type``: geometric or sam2).

Importing this module registers both kinds without importing torch or ``sam2``; the SAM2 kind
imports ``sam2`` only when a run builds it (:class:`~perception.segmentation.Sam2Segmenter`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import draccus

from perception.segmentation import (
    COLOUR_MODELS,
    GeometricSegmenter,
    GeometricSegmenterConfig,
    Sam2Segmenter,
    Segmenter,
)


def round_pad_segmenter(
    pad_radius_m: float, colour_model: str = "fabric_cluster"
) -> GeometricSegmenter:
    """The geometric segmenter that removes round pads of ``pad_radius_m`` (m).

    Args:
        pad_radius_m: the pads' radius.
        colour_model: its colour model (:data:`perception.segmentation.COLOUR_MODELS`).
    """
    config = GeometricSegmenterConfig(colour_model=colour_model).with_round_pads(pad_radius_m)
    return GeometricSegmenter(config)


@dataclass(frozen=True)
class SegmenterConfig(draccus.ChoiceRegistry):
    """Base of the segmenter choices; ``type`` in the config names the registered kind."""

    def build(self, pad_radius_m: float) -> Segmenter:
        """The segmenter this config describes, for pads of ``pad_radius_m`` (m)."""
        raise NotImplementedError(f"{type(self).__name__} does not implement build()")


@SegmenterConfig.register_subclass("geometric")
@dataclass(frozen=True)
class GeometricSegmenterChoice(SegmenterConfig):
    """The geometric segmenter (table plane, fabric colour, pads and arms removed).

    Attributes:
        colour_model: ``fabric_cluster`` (two chroma clusters, the fabric's and the table's) or
            ``table`` (fabric is every colour the table's border does not show; robust to printed
            fabrics and to a fabric of the table's chroma); see :mod:`perception.segmentation`.
    """

    colour_model: str = "fabric_cluster"

    def __post_init__(self) -> None:
        if self.colour_model not in COLOUR_MODELS:
            raise ValueError(
                f"colour_model must be one of {', '.join(COLOUR_MODELS)}, got {self.colour_model!r}"
            )

    def build(self, pad_radius_m: float) -> GeometricSegmenter:
        """The geometric segmenter removing round pads of ``pad_radius_m`` (m)."""
        return round_pad_segmenter(pad_radius_m, self.colour_model)


@SegmenterConfig.register_subclass("sam2")
@dataclass(frozen=True)
class Sam2SegmenterChoice(SegmenterConfig):
    """SAM2 prompted by the geometric segmenter's mask (needs ``pip install sam2``).

    Attributes:
        checkpoint: the SAM2 checkpoint (``.pt``) the user downloaded; required (rtff never
            downloads weights).
        model_config: the SAM2 model config matching the checkpoint, as ``build_sam2`` takes it.
        device: torch device string.
        positive_points: number of interior points of the geometric mask in the prompt, >= 1.
    """

    checkpoint: Path | None = None
    model_config: str = "configs/sam2.1/sam2.1_hiera_t.yaml"
    device: str = "cpu"
    positive_points: int = 3

    def __post_init__(self) -> None:
        if isinstance(self.positive_points, bool) or self.positive_points < 1:
            raise ValueError(f"positive_points must be an integer >= 1, got {self.positive_points}")
        if not self.model_config:
            raise ValueError("model_config must name a SAM2 model config")
        if not self.device:
            raise ValueError("device must name a torch device")

    def build(self, pad_radius_m: float) -> Sam2Segmenter:
        """SAM2 prompted by the geometric segmenter with round pads of ``pad_radius_m`` (m).

        Raises:
            ValueError: no checkpoint is set.
            FileNotFoundError: the checkpoint file does not exist.
            perception.segmentation.Sam2UnavailableError: the ``sam2`` package is not installed.
        """
        if self.checkpoint is None:
            raise ValueError(
                "estimator.segmenter.checkpoint must name a SAM2 checkpoint (.pt) you downloaded "
                "(rtff never downloads weights)"
            )
        return Sam2Segmenter(
            self.checkpoint,
            model_config=self.model_config,
            device=self.device,
            prompt=round_pad_segmenter(pad_radius_m),
            positive_points=self.positive_points,
        )
