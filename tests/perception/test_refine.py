"""Tests of the Chamfer refinement of predicted meshes."""

import numpy as np
import pytest
import torch

from perception.metrics import one_sided_chamfer
from perception.refine import (
    MeshRefiner,
    RefineConfig,
    chamfer_to_nearest,
    edge_length_loss,
    nearest_vertices,
)


def test_edge_length_loss_is_the_mean_absolute_length_change():
    vertices = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    loss, gradient = edge_length_loss(vertices, np.array([[0, 1], [0, 2]]), np.array([1.0, 1.0]))
    assert loss == pytest.approx((1.0 + 0.5) / 2)
    # edge 0-1 too long (pull 1 towards 0), edge 0-2 too short (push 2 away from 0)
    np.testing.assert_allclose(gradient, [[-0.5, 0.5, 0.0], [0.5, 0.0, 0.0], [0.0, -0.5, 0.0]])


def test_chamfer_to_nearest_is_the_mean_point_to_nearest_vertex_distance():
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    points = np.array([[0.0, 0.0, 0.3], [1.0, 0.4, 0.0], [0.9, 0.0, 0.0]])
    nearest = nearest_vertices(points, vertices, "kdtree")
    assert nearest.tolist() == [0, 1, 1]
    loss, gradient = chamfer_to_nearest(points, vertices, nearest)
    assert loss == pytest.approx((0.3 + 0.4 + 0.1) / 3)
    np.testing.assert_allclose(gradient, [[0.0, 0.0, -1.0], [1.0, -1.0, 0.0]] / np.array(3.0))


def _torch_objective(vertices, points, nearest, edges, rest, weights):
    """Eq. 7 to 9 written on torch, for autograd to check the closed-form gradients against."""
    chamfer = torch.linalg.vector_norm(vertices[nearest] - points, dim=-1).mean()
    lengths = torch.linalg.vector_norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], dim=-1)
    return weights[0] * chamfer + weights[1] * (lengths - rest).abs().mean()


def test_closed_form_gradients_match_torch_autograd(rectangle):
    predicted, points = _perturbed(rectangle)
    refiner = MeshRefiner(rectangle, RefineConfig(chamfer_weight=1.0, edge_weight=0.3))
    total, _, gradient = refiner._objective(predicted, points)
    vertices = torch.tensor(predicted, requires_grad=True)
    nearest = torch.from_numpy(nearest_vertices(points, predicted, "kdtree"))
    reference = _torch_objective(
        vertices,
        torch.from_numpy(points),
        nearest,
        torch.from_numpy(rectangle.edges),
        torch.from_numpy(rectangle.rest_lengths),
        (1.0, 0.3),
    )
    reference.backward()
    assert total == pytest.approx(float(reference.detach()), rel=1e-12)
    np.testing.assert_allclose(gradient, vertices.grad.numpy(), rtol=1e-9, atol=1e-15)


def test_the_steps_are_those_of_torch_adam_on_the_objective(rectangle):
    predicted, points = _perturbed(rectangle, seed=2)
    config = RefineConfig(max_points=None)
    refined = MeshRefiner(rectangle, config).refine_vertices(predicted, points)
    vertices = torch.tensor(predicted, requires_grad=True)
    optimiser = torch.optim.Adam([vertices], lr=config.learning_rate)
    for _ in range(config.steps):
        nearest = torch.from_numpy(nearest_vertices(points, vertices.detach().numpy(), "kdtree"))
        optimiser.zero_grad()
        _torch_objective(
            vertices,
            torch.from_numpy(points),
            nearest,
            torch.from_numpy(rectangle.edges),
            torch.from_numpy(rectangle.rest_lengths),
            (config.chamfer_weight, config.edge_weight),
        ).backward()
        optimiser.step()
    np.testing.assert_allclose(refined, vertices.detach().numpy(), rtol=0, atol=1e-12)


@pytest.mark.parametrize("search", ["grid", "cdist"])
def test_every_search_finds_the_nearest_vertices_of_the_kd_tree(search):
    rng = np.random.default_rng(0)
    vertices = rng.uniform(-1, 1, (50, 3))
    points = rng.uniform(-1, 1, (400, 3))
    np.testing.assert_array_equal(
        nearest_vertices(points, vertices, search), nearest_vertices(points, vertices, "kdtree")
    )


def _perturbed(rectangle, seed=0):
    rng = np.random.default_rng(seed)
    truth = rectangle.vertices.copy()
    truth[:, 2] = 0.02 * np.sin(truth[:, 0] * 15.0)
    points = truth[rng.integers(0, len(truth), 2000)] + rng.normal(0, 0.001, (2000, 3))
    predicted = truth + rng.normal(0.0, 0.006, truth.shape) + [0.004, -0.003, 0.002]
    return predicted, points


@pytest.mark.parametrize("search", ["grid", "kdtree", "cdist"])
def test_refinement_lowers_its_objective_and_the_chamfer_distance(rectangle, search):
    predicted, points = _perturbed(rectangle)
    refiner = MeshRefiner(rectangle, RefineConfig(neighbour_search=search))
    result = refiner.refine(predicted, points)
    assert result.objective_after < result.objective_before
    assert result.chamfer_after < result.chamfer_before
    assert result.chamfer_before == pytest.approx(one_sided_chamfer(points, predicted))
    assert result.chamfer_after == pytest.approx(one_sided_chamfer(points, result.vertices))
    moved = np.linalg.norm(result.vertices - predicted, axis=1)
    assert 0.0 < moved.max() <= 5 * 2e-3 * np.sqrt(3) + 1e-9  # Adam: ~lr per coordinate per step


def test_more_steps_lower_the_objective_further(rectangle):
    predicted, points = _perturbed(rectangle, seed=1)
    five = MeshRefiner(rectangle).refine(predicted, points)
    twenty = MeshRefiner(rectangle, RefineConfig(steps=20)).refine(predicted, points)
    assert twenty.objective_after < five.objective_after


def test_zero_steps_leave_the_mesh_unchanged(rectangle):
    predicted, points = _perturbed(rectangle)
    result = MeshRefiner(rectangle, RefineConfig(steps=0)).refine(predicted, points)
    np.testing.assert_array_equal(result.vertices, predicted)
    assert result.objective_after == result.objective_before


def test_bad_inputs_and_configs_are_refused(rectangle):
    refiner = MeshRefiner(rectangle)
    with pytest.raises(ValueError, match=r"\(150, 3\)"):
        refiner.refine(np.zeros((10, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="at least one"):
        refiner.refine(rectangle.vertices, np.zeros((0, 3)))
    with pytest.raises(ValueError, match="steps"):
        RefineConfig(steps=-1)
    with pytest.raises(ValueError, match="learning_rate"):
        RefineConfig(learning_rate=0.0)
    with pytest.raises(ValueError, match="neighbour_search"):
        RefineConfig(neighbour_search="brute")
    with pytest.raises(ValueError, match="max_points"):
        RefineConfig(max_points=0)


def test_large_clouds_are_thinned_by_a_stride_and_small_ones_kept(rectangle):
    points = np.arange(3 * 4500, dtype=float).reshape(-1, 3)
    refiner = MeshRefiner(rectangle, RefineConfig(max_points=2000))
    thinned = refiner.thin(points)
    assert len(thinned) == 1500 and np.array_equal(thinned, points[::3])
    assert np.array_equal(refiner.thin(points[:2000]), points[:2000])
    assert len(MeshRefiner(rectangle, RefineConfig(max_points=None)).thin(points)) == 4500


def test_refine_vertices_is_the_mesh_of_refine(rectangle):
    predicted, points = _perturbed(rectangle)
    refiner = MeshRefiner(rectangle, RefineConfig(max_points=500))
    np.testing.assert_array_equal(
        refiner.refine_vertices(predicted, points), refiner.refine(predicted, points).vertices
    )
