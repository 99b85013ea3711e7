import numpy as np
import pytest
from fabric_shapes import folded_flap, ridge

from control.policies.wrinkles import (
    PanelGeometry,
    body_pose,
    compression_direction,
    excess_length,
    find_wrinkles,
    flat_vertices,
)
from perception.metrics import place_mesh


@pytest.fixture(scope="module")
def geometry(template):
    return PanelGeometry(template)


def test_a_flat_panel_has_no_wrinkles(geometry, template):
    assert find_wrinkles(geometry, place_mesh(template.vertices, 0.1, 0.0, 1.0)) == []


@pytest.mark.parametrize("yaw", [0.0, 0.6, np.pi / 2, 2.5])
def test_a_single_ridge_is_found_with_its_direction(geometry, template, yaw):
    local, _ = ridge(template.vertices)
    wrinkles = find_wrinkles(geometry, place_mesh(local, 0.05, -0.02, yaw))
    assert len(wrinkles) == 1
    wrinkle = wrinkles[0]
    along = np.array([np.cos(yaw), np.sin(yaw)])  # the ridge runs along the template's x axis
    assert abs(wrinkle.direction @ along) > 0.98
    assert abs(wrinkle.normal @ along) < 0.2
    assert wrinkle.peak_height == pytest.approx(0.03, rel=0.05)
    np.testing.assert_allclose(wrinkle.rest_centre, [0.0, 0.0], atol=0.02)


def test_two_separate_ridges_are_two_wrinkles_largest_first(geometry, template):
    first, _ = ridge(template.vertices, height=0.02, width=0.015, centre_y=0.12)
    both, _ = ridge(first, height=0.035, width=0.02, centre_y=-0.12)
    wrinkles = find_wrinkles(geometry, both)
    assert len(wrinkles) == 2
    assert wrinkles[0].volume > wrinkles[1].volume
    assert wrinkles[0].rest_centre[1] < 0 < wrinkles[1].rest_centre[1]


def test_compression_direction_of_a_squeezed_panel(geometry, template):
    squeezed = template.vertices * [0.8, 1.0, 0.0]
    direction, stretch = compression_direction(geometry, squeezed, np.arange(template.n_vertices))
    assert abs(direction[0]) > 0.999
    assert stretch == pytest.approx(0.8, abs=1e-9)


def test_excess_length_is_the_fabric_drawn_into_the_ridge(geometry, template):
    local, total_drawn = ridge(template.vertices)
    top, bottom = template.keypoints["neckline"], template.keypoints["hem_center"]  # both on x = 0
    assert excess_length(geometry, local, top, bottom) == pytest.approx(total_drawn, rel=0.02)
    stretched = template.vertices * [1.0, 1.1, 0.0]
    assert excess_length(geometry, stretched, top, bottom) < 0


def test_flat_vertices_exclude_raised_fabric_and_the_rim(geometry, template):
    local, _ = ridge(template.vertices)
    mask = flat_vertices(geometry, local, height_tolerance=0.005, edge_margin=0.04)
    assert not np.any(mask & (local[:, 2] > 0.005))
    assert not np.any(mask[template.boundary])
    assert geometry.boundary_distance[template.boundary].max() == 0.0
    assert mask.sum() > 0.4 * template.n_vertices


def test_body_pose_places_the_rest_template_on_the_flat_body(geometry, template):
    local, flap = folded_flap(template.vertices)
    mesh = place_mesh(local, 0.05, -0.03, 0.7)
    rotation, translation = body_pose(geometry, mesh, height_tolerance=0.005)
    home = template.vertices[:, :2] @ rotation.T + translation
    placed = place_mesh(template.vertices, 0.05, -0.03, 0.7)[:, :2]
    np.testing.assert_allclose(home, placed, atol=1e-9)  # the flap does not bias the fit
    assert np.linalg.norm(home[flap] - mesh[flap, :2], axis=1).min() > 0.0
