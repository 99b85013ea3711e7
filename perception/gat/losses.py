"""The training loss of :class:`~perception.gat.model.MeshGAT` (section IV-A, eq. 4 to 6).

The method's loss of the predicted mesh is

    ``L = L_Vtx + λ_k L_Key + λ_c L_Cham``,

with ``L_Vtx`` the mean ℓ1 norm of the vertex errors (:func:`vertex_loss`), ``L_Key`` the same
over the template's keypoints (:func:`keypoint_loss`) and ``L_Cham`` the one-sided Chamfer
distance from ``Q^SIM`` (points of the height image, :class:`DepthPoints`, so occluded pixels
give none) to the predicted vertices (:func:`chamfer_loss`). :func:`training_loss` adds
``L_Vtx + λ_k L_Key`` of the model's earlier stages (its rigid stage and intermediate rounds).
The orientation scorer learns with a binary cross-entropy ``λ_o L_Orient``
(:func:`orientation_loss`) on the model's candidate frames of each image, labelled upright
within :data:`UPRIGHT_TOLERANCE` of the true orientation; the rounds learn in the candidate
frame nearest to the true orientation (:func:`training_frames`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch.nn import functional

from perception.gat.model import MeshGAT, wrap_angle
from perception.rasterize import RasterConfig

UPRIGHT_TOLERANCE = math.radians(30.0)
"""A frame within this angle of the panel's orientation counts as upright."""


@dataclass(frozen=True)
class LossWeights:
    """``λ_k`` and ``λ_c`` of the training loss (the method's defaults) and ``λ_o``."""

    keypoint: float = 1.0
    chamfer: float = 0.5
    orientation: float = 1.0

    def __post_init__(self) -> None:
        if min(self.keypoint, self.chamfer, self.orientation) < 0.0:
            raise ValueError(
                f"loss weights must be >= 0, got {self.keypoint}, {self.chamfer}, "
                f"{self.orientation}"
            )


def vertex_loss(predicted: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """``L_Vtx`` (eq. 4): mean over batch and vertices of ``‖v̂_i - v_i‖₁``, metres."""
    return (predicted - truth).abs().sum(dim=-1).mean()


def keypoint_loss(
    predicted: torch.Tensor, truth: torch.Tensor, keypoints: torch.Tensor
) -> torch.Tensor:
    """``L_Key`` (eq. 5): ``L_Vtx`` over the keypoint vertices (0 for a template without any)."""
    if keypoints.numel() == 0:
        return predicted.new_zeros(())
    return vertex_loss(predicted[:, keypoints], truth[:, keypoints])


def chamfer_loss(points: torch.Tensor, valid: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """``L_Cham`` (eq. 6): mean distance from each point to its nearest predicted vertex.

    The nearest vertex is found without gradients; the distance to it is differentiated (the
    gradient of the min almost everywhere).

    Args:
        points: (B, K, 3) points ``Q^SIM`` per image.
        valid: (B,) whether an image has points at all (fully hidden ones are left out).
        vertices: (B, N, 3) predicted meshes.
    """
    if not bool(valid.any()):
        return vertices.new_zeros(())
    points, vertices = points[valid], vertices[valid]
    with torch.no_grad():
        nearest = torch.cdist(points, vertices).argmin(dim=-1)
    gathered = torch.gather(vertices, 1, nearest.unsqueeze(-1).expand(-1, -1, 3))
    return torch.linalg.vector_norm(gathered - points, dim=-1).mean()


class DepthPoints:
    """Draws ``Q^SIM`` from a batch of height images: occupied pixel centres at their heights.

    Args:
        raster: the images' geometry and normalisation.
        count: points per image (drawn uniformly with replacement among the occupied pixels).
    """

    def __init__(self, raster: RasterConfig, count: int) -> None:
        self.raster = raster
        self.count = count
        self.centres = torch.as_tensor(raster.pixel_centres().reshape(-1, 2), dtype=torch.float32)

    def __call__(
        self, depth: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 1, R, R) images -> ((B, K, 3) points, (B,) images with any occupied pixel)."""
        flat = depth.reshape(len(depth), -1)
        occupied = flat > 0.0
        valid = occupied.any(dim=1)
        weights = occupied.float() + (~valid).float().unsqueeze(1)
        generator_device = "cpu" if generator is None else generator.device
        index = torch.multinomial(
            weights.to(generator_device), self.count, replacement=True, generator=generator
        ).to(depth.device)
        centres = self.centres.to(depth.device)[index]
        values = torch.gather(flat, 1, index)
        floor, top = self.raster.floor, self.raster.max_height_m
        heights = (values - floor) / (1.0 - floor) * top
        return torch.cat([centres, heights.unsqueeze(-1)], dim=-1), valid


@dataclass(frozen=True)
class LossTerms:
    """The training loss of one batch and its terms (those of the last round)."""

    total: torch.Tensor
    vertex: float
    keypoint: float
    chamfer: float


def training_frames(candidates: torch.Tensor, true_yaw: torch.Tensor) -> torch.Tensor:
    """(B,) the canonical frames to train the rounds in.

    Of the (B, C) candidate frames (:meth:`perception.gat.MeshGAT.candidate_yaws`), the one
    nearest to the (B,) true orientation (:func:`perception.gat.rigid_yaw`): the one inference
    picks when the orientation scorer is right.
    """
    off = wrap_angle(candidates - true_yaw[:, None]).abs()
    return candidates.gather(1, off.argmin(dim=1, keepdim=True)).squeeze(1)


def orientation_loss(
    model: MeshGAT,
    depth: torch.Tensor,
    candidates: torch.Tensor,
    true_yaw: torch.Tensor,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """``L_Orient``: cross-entropy of the orientation scorer on every candidate frame.

    A candidate is upright when it lies within :data:`UPRIGHT_TOLERANCE` of the true
    orientation; the true orientation turned by up to ±10° joins the candidates as one more
    upright example, so every image has one.

    Args:
        model: the model whose scorer learns.
        depth: (B, 1, R, R) images.
        candidates: (B, C) their candidate frames.
        true_yaw: (B,) their panels' orientations.
        generator: draws the jitter of the extra upright example.
    """
    jitter = (torch.rand(len(depth), generator=generator) * 2.0 - 1.0).to(depth.device)
    yaws = torch.cat([candidates, (true_yaw + math.radians(10.0) * jitter)[:, None]], 1)
    labels = (wrap_angle(yaws - true_yaw[:, None]).abs() < UPRIGHT_TOLERANCE).float()
    logits = model.upright_logits(depth, yaws)
    return functional.binary_cross_entropy_with_logits(logits, labels)


def training_loss(
    rounds: list[torch.Tensor],
    truth: torch.Tensor,
    keypoints: torch.Tensor,
    points: torch.Tensor,
    valid: torch.Tensor,
    weights: LossWeights,
) -> LossTerms:
    """The training loss of a batch: the method's loss of the prediction, deep supervision before.

    ``L_Vtx + λ_k L_Key + λ_c L_Cham`` of the last stage plus ``L_Vtx + λ_k L_Key`` of each
    earlier one (the rigid stage and the intermediate rounds).

    Returns:
        The total and the prediction's (last stage's) three terms.
    """
    total = truth.new_zeros(())
    for mesh in rounds[:-1]:
        total = (
            total
            + vertex_loss(mesh, truth)
            + weights.keypoint * keypoint_loss(mesh, truth, keypoints)
        )
    terms = (
        vertex_loss(rounds[-1], truth),
        keypoint_loss(rounds[-1], truth, keypoints),
        chamfer_loss(points, valid, rounds[-1]),
    )
    total = total + terms[0] + weights.keypoint * terms[1] + weights.chamfer * terms[2]
    return LossTerms(total, *(float(term.detach()) for term in terms))
