import numpy as np
import pytest

from perception import metrics


def _rotate_about_centroid(vertices, angle, shift):
    centroid = vertices.mean(axis=0)
    return (
        metrics.place_mesh(vertices - centroid, 0.0, 0.0, angle)
        + centroid
        + np.array([*shift, 0.0])
    )


def test_alignment_errors_are_per_vertex_differences():
    current = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 0.1], [3.0, -1.0, 0.2]])
    target = np.array([[0.5, 2.0, 0.0], [0.0, 1.0, 0.0], [3.0, -1.0, 0.0]])
    np.testing.assert_allclose(
        metrics.alignment_errors(current, target),
        [[0.5, 0.0, 0.0], [0.0, -1.0, 0.1], [0.0, 0.0, 0.2]],
    )
    np.testing.assert_allclose(
        metrics.mean_alignment_error(current, target), [0.5 / 3, -1 / 3, 0.1]
    )
    assert metrics.mean_alignment_error_norm(current, target) == pytest.approx(
        np.sqrt((0.5 / 3) ** 2 + (1 / 3) ** 2 + 0.1**2)
    )


def test_meshes_of_different_size_are_rejected():
    with pytest.raises(ValueError, match="same N"):
        metrics.alignment_errors(np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        metrics.mean_vertex_error(np.zeros((3, 2)), np.zeros((3, 2)))


def test_flatness_counts_vertices_within_the_tolerance_inclusive():
    heights = np.array([0.0, 0.004, 0.005, 0.0051, 0.02, -0.003, 0.05, 0.0])
    vertices = np.column_stack([np.zeros(8), np.zeros(8), heights])
    assert metrics.flatness(vertices) == pytest.approx(5 / 8)
    assert metrics.flatness(vertices, tolerance_m=0.03) == pytest.approx(7 / 8)
    assert metrics.flatness(vertices + [0, 0, 0.01], table_z=0.01) == pytest.approx(5 / 8)
    with pytest.raises(ValueError, match="tolerance"):
        metrics.flatness(vertices, tolerance_m=-1.0)


def test_flat_template_is_fully_flat(template):
    assert metrics.flatness(template.vertices) == 1.0


def test_planar_pose_error_recovers_30_degrees_and_the_shift(template):
    target = metrics.target_mesh(template, 0.05, -0.02, 0.4)
    current = _rotate_about_centroid(target, np.radians(30.0), (0.1, -0.05))
    pose = metrics.planar_pose_error(current, target)
    assert pose.x == pytest.approx(0.1, abs=1e-12)
    assert pose.y == pytest.approx(-0.05, abs=1e-12)
    assert np.degrees(pose.theta) == pytest.approx(30.0, abs=1e-9)
    assert pose.translation_norm == pytest.approx(np.hypot(0.1, 0.05))
    np.testing.assert_allclose(pose.as_vector(), [0.1, -0.05, np.radians(30)], atol=1e-12)


def test_planar_pose_error_translation_equals_mean_error_xy(template):
    target = metrics.target_mesh(template, 0.0, 0.0, 0.0)
    current = _rotate_about_centroid(target, -1.0, (0.03, 0.02))
    pose = metrics.planar_pose_error(current, target)
    np.testing.assert_allclose(
        [pose.x, pose.y], metrics.mean_alignment_error(current, target)[:2], atol=1e-12
    )


@pytest.mark.parametrize("angle_deg", [-179.0, -90.0, 0.0, 45.0, 179.0])
def test_planar_pose_error_covers_the_full_circle(rectangle, angle_deg):
    target = rectangle.vertices
    current = _rotate_about_centroid(target, np.radians(angle_deg), (0.0, 0.0))
    assert np.degrees(metrics.planar_pose_error(current, target).theta) == pytest.approx(
        angle_deg, abs=1e-9
    )


def test_planar_pose_error_ignores_heights(template):
    target = template.vertices
    current = target + np.array([0.01, 0.0, 0.0])
    current[:, 2] = np.random.default_rng(0).uniform(0, 0.05, len(current))
    pose = metrics.planar_pose_error(current, target)
    assert (pose.x, pose.y, pose.theta) == pytest.approx((0.01, 0.0, 0.0), abs=1e-12)


def test_rigid_pose_error_recovers_a_3d_rotation(template):
    rng = np.random.default_rng(1)
    target = template.vertices + np.column_stack(
        [np.zeros((template.n_vertices, 2)), rng.normal(0, 0.01, template.n_vertices)]
    )
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = 0.7
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rotation = np.eye(3) + np.sin(angle) * skew + (1 - np.cos(angle)) * skew @ skew
    centroid = target.mean(axis=0)
    shift = np.array([0.1, -0.2, 0.05])
    current = (target - centroid) @ rotation.T + centroid + shift
    estimated, translation = metrics.rigid_pose_error(current, target)
    np.testing.assert_allclose(estimated, rotation, atol=1e-9)
    np.testing.assert_allclose(translation, shift, atol=1e-12)


def test_rigid_pose_error_of_flat_meshes_is_a_proper_rotation(template):
    target = template.vertices
    current = _rotate_about_centroid(target, 0.3, (0.0, 0.0))
    rotation, _ = metrics.rigid_pose_error(current, target)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    assert np.degrees(np.arctan2(rotation[1, 0], rotation[0, 0])) == pytest.approx(np.degrees(0.3))


def test_iou_of_a_mesh_with_itself_is_one(template):
    assert metrics.projected_iou(
        template.vertices, template.vertices, template.faces
    ) == pytest.approx(1.0)


@pytest.mark.parametrize("shift", [0.05, 0.1, 0.2])
def test_iou_of_a_shifted_rectangle_matches_the_analytic_overlap(rectangle, shift):
    width = 0.4
    moved = rectangle.vertices + np.array([shift, 0.0, 0.0])
    expected = (width - shift) / (width + shift)
    assert metrics.projected_iou(moved, rectangle.vertices, rectangle.faces) == pytest.approx(
        expected, rel=1e-6
    )


def test_iou_of_disjoint_meshes_is_zero(rectangle):
    moved = rectangle.vertices + np.array([1.0, 0.0, 0.0])
    assert metrics.projected_iou(moved, rectangle.vertices, rectangle.faces) == 0.0


def test_iou_counts_a_folded_panel_once():
    # two unit squares side by side; folding the right one over the left halves the footprint
    flat = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0]], dtype=float)
    faces = np.array([[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]])
    folded = flat.copy()
    folded[[2, 5], 0] = 0.0
    folded[[2, 5], 2] = 0.002
    assert metrics.projected_iou(folded, flat, faces) == pytest.approx(0.5, rel=1e-9)
    assert metrics.footprint(folded, faces).area == pytest.approx(1.0)


def test_iou_is_symmetric_and_rotation_invariant_for_a_square():
    from perception.outline import Outline
    from perception.template import TemplateMesh

    square = TemplateMesh.from_outline(
        Outline(np.array([[0, 0], [0.3, 0], [0.3, 0.3], [0, 0.3]])), n_vertices=80
    )
    turned = metrics.place_mesh(square.vertices, 0.0, 0.0, np.pi / 2)
    assert metrics.projected_iou(turned, square.vertices, square.faces) == pytest.approx(
        1.0, rel=1e-6
    )
    rotated = metrics.place_mesh(square.vertices, 0.0, 0.0, np.pi / 4)
    a = metrics.projected_iou(rotated, square.vertices, square.faces)
    b = metrics.projected_iou(square.vertices, rotated, square.faces)
    # a square and the same square turned by 45 degrees: overlap is the regular octagon
    side = 0.3
    octagon = 2 * (1 + np.sqrt(2)) * (side / (1 + np.sqrt(2))) ** 2
    assert a == pytest.approx(b)
    assert a == pytest.approx(octagon / (2 * side**2 - octagon), rel=1e-6)


def test_mean_vertex_and_keypoint_errors(template):
    offset = np.array([0.003, -0.004, 0.0])
    moved = template.vertices + offset
    assert metrics.mean_vertex_error(moved, template.vertices) == pytest.approx(0.005)
    assert metrics.mean_keypoint_error(moved, template.vertices, template) == pytest.approx(0.005)
    keypoint_only = template.vertices.copy()
    keypoint_only[template.keypoints["neckline"]] += [0.0, 0.0, 0.1]
    assert metrics.mean_keypoint_error(keypoint_only, template.vertices, template) == pytest.approx(
        0.1 / len(template.keypoints)
    )
    assert metrics.mean_vertex_error(keypoint_only, template.vertices) == pytest.approx(
        0.1 / template.n_vertices
    )


def test_one_sided_chamfer_measures_from_points_to_vertices():
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    points = np.array([[0.0, 0.0, 0.2], [1.0, 0.1, 0.0], [0.5, 0.0, 0.0]])
    assert metrics.one_sided_chamfer(points, vertices) == pytest.approx((0.2 + 0.1 + 0.5) / 3)
    # one-sided: extra vertices far from every point do not count
    more = np.vstack([vertices, [[5.0, 5.0, 5.0]]])
    assert metrics.one_sided_chamfer(points, more) == pytest.approx((0.2 + 0.1 + 0.5) / 3)
    with pytest.raises(ValueError, match="at least one point"):
        metrics.one_sided_chamfer(np.zeros((0, 3)), vertices)


def test_target_mesh_places_the_template_origin_and_yaw(template):
    target = metrics.target_mesh(template, 0.12, -0.07, np.pi / 2)
    np.testing.assert_allclose(target[:, 2], 0.0)
    np.testing.assert_allclose(
        target.mean(axis=0)[:2] - [0.12, -0.07],
        template.vertices.mean(axis=0)[:2] @ [[0, 1], [-1, 0]],
        atol=1e-12,
    )
    neck = template.keypoints["neckline"]
    # the neckline points along +y in the template; yaw 90 degrees turns it to -x
    direction = target[neck, :2] - [0.12, -0.07]
    assert direction[0] < 0 and abs(direction[1]) < 1e-9
    pose = metrics.planar_pose_error(target, metrics.target_mesh(template, 0.0, 0.0, 0.0))
    assert np.degrees(pose.theta) == pytest.approx(90.0)


def test_footprint_shortcut_agrees_with_the_union_of_triangles(template):
    import shapely

    placed = metrics.target_mesh(template, 0.1, 0.05, 0.7)
    union = shapely.union_all(shapely.polygons(placed[template.faces][:, :, :2]))
    fast = metrics.footprint(placed, template.faces)
    assert fast.area == pytest.approx(union.area, rel=1e-12)
    assert shapely.symmetric_difference(fast, union).area < 1e-12
