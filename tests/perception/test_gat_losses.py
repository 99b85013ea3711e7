"""Tests of MeshGAT's training loss (:mod:`perception.gat.losses`)."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from perception.gat import MeshGAT, MeshGATConfig, rigid_yaw, wrap_angle
from perception.gat.losses import (
    DepthPoints,
    LossWeights,
    chamfer_loss,
    keypoint_loss,
    orientation_loss,
    training_frames,
    training_loss,
    vertex_loss,
)
from perception.metrics import place_mesh
from perception.rasterize import RasterConfig

RASTER = RasterConfig(resolution=32, extent_m=0.8)
TINY = MeshGATConfig(
    encoder_width=4, global_features=8, local_features=8, hidden=4, heads=2, layers=1
)


def test_vertex_and_keypoint_losses_are_mean_l1_norms():
    predicted = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]])
    truth = torch.tensor([[[1.0, 0.0, 0.0], [1.0, 1.0, -1.0], [0.0, -3.0, 0.0]]])
    assert float(vertex_loss(predicted, truth)) == pytest.approx((1 + 2 + 3) / 3)
    assert float(keypoint_loss(predicted, truth, torch.tensor([1, 2]))) == pytest.approx(2.5)
    assert float(keypoint_loss(predicted, truth, torch.tensor([], dtype=torch.long))) == 0.0


def test_chamfer_loss_is_the_mean_distance_to_the_nearest_vertex_of_valid_images():
    vertices = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]] * 2, requires_grad=True)
    points = torch.tensor([[[0.0, 0.0, 1.0], [1.0, 2.0, 0.0]], [[9.0, 9.0, 9.0]] * 2])
    loss = chamfer_loss(points, torch.tensor([True, False]), vertices)
    assert float(loss.detach()) == pytest.approx((1.0 + 2.0) / 2)
    loss.backward()
    np.testing.assert_allclose(vertices.grad[0].numpy(), [[0, 0, -0.5], [0, -0.5, 0]])
    assert float(vertices.grad[1].abs().sum()) == 0.0


def test_training_loss_weights_the_terms_and_supervises_the_earlier_stages():
    truth = torch.zeros(1, 2, 3)
    mesh = torch.tensor([[[0.1, 0.0, 0.0], [0.0, 0.0, 0.2]]])
    points = torch.tensor([[[0.1, 0.0, 0.05]]])
    valid = torch.tensor([True])
    weights = LossWeights(keypoint=2.0, chamfer=0.5)
    one = training_loss([mesh], truth, torch.tensor([0]), points, valid, weights)
    assert one.vertex == pytest.approx(0.15)
    assert one.keypoint == pytest.approx(0.1)
    assert one.chamfer == pytest.approx(0.05, abs=1e-6)
    assert float(one.total) == pytest.approx(0.15 + 2.0 * 0.1 + 0.5 * 0.05, abs=1e-6)
    two = training_loss([mesh, mesh], truth, torch.tensor([0]), points, valid, weights)
    earlier = 0.15 + 2.0 * 0.1  # no Chamfer term for the earlier stage
    assert float(two.total) == pytest.approx(earlier + float(one.total), abs=1e-6)


def test_training_frames_flip_a_yaw_search_that_lands_more_than_90_degrees_off(rectangle):
    model = MeshGAT(rectangle, replace(TINY, image_size=64, yaw_hypotheses=72)).eval()
    image = torch.from_numpy(model._footprint(rectangle, 0.5).astype(np.float32))[None, None]
    image = image.repeat(2, 1, 1, 1) * 0.2
    searched = model.initial_yaw(image)
    upright = torch.as_tensor(place_mesh(rectangle.vertices, 0.0, 0.0, 0.5), dtype=torch.float32)
    flipped = torch.as_tensor(
        place_mesh(rectangle.vertices, 0.0, 0.0, 0.5 + np.pi), dtype=torch.float32
    )
    true_yaw = rigid_yaw(model.rest, torch.stack([upright, flipped]))
    frames = training_frames(model.candidate_yaws(image), true_yaw)
    turn = wrap_angle(frames - searched).abs()
    assert float(turn[0]) == pytest.approx(0.0, abs=1e-6)
    assert float(turn[1]) == pytest.approx(np.pi, abs=1e-5)


def test_orientation_loss_is_the_cross_entropy_over_the_candidates_and_the_truth(rectangle):
    model = MeshGAT(rectangle, replace(TINY, image_size=32, yaw_hypotheses=0)).eval()
    image = torch.rand(3, 1, 32, 32)
    truth = torch.as_tensor(rectangle.vertices, dtype=torch.float32).expand(3, -1, -1)
    candidates, true_yaw = model.candidate_yaws(image), rigid_yaw(model.rest, truth)
    loss = orientation_loss(model, image, candidates, true_yaw).detach()
    assert float(loss) == pytest.approx(np.log(2.0))  # logit 0 everywhere
    with torch.no_grad():
        model.orientation.logit.bias.fill_(2.0)  # "upright" to all
    # candidates 0 (upright) and 180 degrees (not), plus the jittered truth (upright)
    expected = (2.0 * np.log1p(np.exp(-2.0)) + np.log1p(np.exp(2.0))) / 3.0
    loss = orientation_loss(model, image, candidates, true_yaw).detach()
    assert float(loss) == pytest.approx(expected, rel=1e-5)


def test_depth_points_sit_on_occupied_pixels_at_their_decoded_heights():
    image = torch.zeros(2, 1, 32, 32)
    image[0, 0, 3, 4] = RASTER.floor
    image[0, 0, 10, 20] = RASTER.encode(0.05)
    points, valid = DepthPoints(RASTER, 64)(image, torch.Generator().manual_seed(0))
    assert points.shape == (2, 64, 3) and valid.tolist() == [True, False]
    centres = RASTER.pixel_centres()
    expected = {
        (round(centres[3, 4, 0], 6), round(centres[3, 4, 1], 6), 0.0),
        (round(centres[10, 20, 0], 6), round(centres[10, 20, 1], 6), 0.05),
    }
    drawn = {tuple(round(float(v), 6) for v in p) for p in points[0]}
    assert drawn == expected


def test_loss_weights_must_not_be_negative():
    with pytest.raises(ValueError, match="loss weights"):
        LossWeights(keypoint=-1.0)
