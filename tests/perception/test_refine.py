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
    vertices = torch.tensor([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    edges = torch.tensor([[0, 1], [0, 2]])
    rest = torch.tensor([1.0, 1.0])
    assert float(edge_length_loss(vertices, edges, rest)) == pytest.approx((1.0 + 0.5) / 2)


def test_chamfer_to_nearest_is_the_mean_point_to_nearest_vertex_distance():
    vertices = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    points = torch.tensor([[0.0, 0.0, 0.3], [1.0, 0.4, 0.0], [0.9, 0.0, 0.0]])
    nearest = nearest_vertices(points, vertices, "kdtree")
    assert nearest.tolist() == [0, 1, 1]
    assert float(chamfer_to_nearest(points, vertices, nearest)) == pytest.approx(
        (0.3 + 0.4 + 0.1) / 3
    )


def test_kdtree_and_cdist_find_the_same_nearest_vertices():
    rng = np.random.default_rng(0)
    vertices = torch.from_numpy(rng.uniform(-1, 1, (50, 3)))
    points = torch.from_numpy(rng.uniform(-1, 1, (400, 3)))
    assert torch.equal(
        nearest_vertices(points, vertices, "kdtree"), nearest_vertices(points, vertices, "cdist")
    )


def _perturbed(rectangle, seed=0):
    rng = np.random.default_rng(seed)
    truth = rectangle.vertices.copy()
    truth[:, 2] = 0.02 * np.sin(truth[:, 0] * 15.0)
    points = truth[rng.integers(0, len(truth), 2000)] + rng.normal(0, 0.001, (2000, 3))
    predicted = truth + rng.normal(0.0, 0.006, truth.shape) + [0.004, -0.003, 0.002]
    return predicted, points


@pytest.mark.parametrize("search", ["kdtree", "cdist"])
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
