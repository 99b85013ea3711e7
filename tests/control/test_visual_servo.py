import numpy as np
import pytest

from control.visual_servo import (
    VisualServo,
    VisualServoConfig,
    grasp_matrix,
    interaction_matrix,
)
from perception.metrics import place_mesh, planar_pose_error
from perception.template import default_template

CONTROL_PERIOD = 0.05
MAX_STEPS = 150  # 7.5 s at 20 Hz; the law needs about 100 from the worst starts


@pytest.fixture(scope="module")
def template():
    return default_template()


def rigid_about(vertices, centre, angle, shift):
    """Rotate (N, 3) vertices by ``angle`` about the vertical through ``centre``, then shift."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.array(vertices, dtype=float)
    xy = out[:, :2] - centre
    out[:, :2] = xy @ np.array([[c, s], [-s, c]]) + centre + shift
    return out


def follow_pads(mesh, grasps, new_grasps):
    """The panel glued to two pads: the planar rigid motion that best maps old onto new grasps."""
    old_c, new_c = grasps.mean(axis=0), new_grasps.mean(axis=0)
    a, b = grasps - old_c, new_grasps - new_c
    angle = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
    return rigid_about(mesh, old_c, angle, new_c - old_c)


def test_pseudo_inverse_of_interaction_matrix_is_the_grasp_matrix():
    grasps = np.array([[-0.15, -0.1], [0.12, -0.05]])
    centroid = np.array([0.01, 0.03])
    L = interaction_matrix(grasps, centroid)
    G = grasp_matrix(grasps, centroid)
    assert L.shape == (3, 6)
    np.testing.assert_allclose(L @ G, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.linalg.pinv(L), G, atol=1e-12)


def test_grasp_matrix_gives_rigid_pad_velocities():
    grasps = np.array([[-0.2, 0.0], [0.2, 0.0]])
    twists = grasp_matrix(grasps, np.zeros(2)) @ np.array([0.0, 0.0, 1.0])
    # Pure rotation about the centroid: the left pad moves -y, the right pad +y.
    np.testing.assert_allclose(twists, [0.0, -0.2, 1.0, 0.0, 0.2, 1.0])


def test_command_is_one_rigid_motion_with_constant_force(template):
    target = place_mesh(template.vertices, 0.6, 0.1, 0.2)
    current = rigid_about(target, target[:, :2].mean(axis=0), 0.1, np.array([0.02, -0.01]))
    grasps = current[
        [template.keypoints["left_hem_corner"], template.keypoints["right_hem_corner"]]
    ]
    result = VisualServo(VisualServoConfig(pressing_force=3.0)).command(current, target, grasps)
    left, right = result.command.left, result.command.right
    assert left.wz == pytest.approx(right.wz)
    assert left.fz == right.fz == 3.0
    rigid = grasp_matrix(grasps[:, :2], current[:, :2].mean(axis=0)) @ result.panel_twist
    np.testing.assert_allclose(result.command.as_vector()[[0, 1, 2, 4, 5, 6]], rigid, atol=1e-12)
    # It moves against the error.
    assert np.dot(result.panel_twist, result.error.as_vector()) < 0


def test_saturation_bounds_pad_speed_and_yaw_rate(template):
    config = VisualServoConfig(gain=5.0, max_linear_speed=0.02, max_angular_speed=0.1)
    target = place_mesh(template.vertices, 0.0, 0.0, 0.0)
    current = rigid_about(target, np.zeros(2), 0.5, np.array([0.05, 0.05]))
    grasps = current[[template.keypoints["left_shoulder"], template.keypoints["right_hem_corner"]]]
    result = VisualServo(config).command(current, target, grasps)
    assert result.saturation < 1.0
    for arm in (result.command.left, result.command.right):
        assert np.hypot(arm.vx, arm.vy) <= config.max_linear_speed + 1e-12
        assert abs(arm.wz) <= config.max_angular_speed + 1e-12


def test_zero_error_gives_zero_twist(template):
    target = place_mesh(template.vertices, 0.3, 0.2, 1.0)
    result = VisualServo().command(target, target, target[[0, 9]])
    np.testing.assert_allclose(result.command.as_vector()[[0, 1, 2, 4, 5, 6]], 0.0, atol=1e-12)
    assert result.saturation == 1.0


def test_rejects_bad_grasps_and_config(template):
    with pytest.raises(ValueError, match="grasps"):
        VisualServo().command(template.vertices, template.vertices, np.zeros(3))
    with pytest.raises(ValueError, match="max_angular_speed"):
        VisualServoConfig(max_angular_speed=0.0)


def test_closed_loop_converges_on_a_rigid_panel_from_random_starts(template):
    rng = np.random.default_rng(20)
    servo = VisualServo()
    for _ in range(20):
        target = place_mesh(
            template.vertices, *rng.uniform(-0.2, 0.2, 2), rng.uniform(-np.pi, np.pi)
        )
        distance = rng.uniform(0.0, 0.05)
        direction = rng.uniform(-np.pi, np.pi)
        shift = distance * np.array([np.cos(direction), np.sin(direction)])
        start_angle = np.radians(rng.uniform(-30.0, 30.0))
        current = rigid_about(target, target[:, :2].mean(axis=0), start_angle, shift)
        grasp_ids = rng.choice(template.n_vertices, size=2, replace=False)
        errors = []
        for _ in range(MAX_STEPS):
            error = planar_pose_error(current, target)
            errors.append(error.translation_norm + 0.2 * abs(error.theta))
            if error.translation_norm < 1e-3 and abs(error.theta) < np.radians(0.1):
                break
            grasps = current[grasp_ids, :2]
            result = servo.command(current, target, grasps)
            velocities = result.command.as_vector().reshape(2, 4)[:, :2]
            current = follow_pads(current, grasps, grasps + CONTROL_PERIOD * velocities)
        else:
            pytest.fail(f"no convergence within {MAX_STEPS} steps: final error {error}")
        assert np.all(np.diff(errors) <= 1e-9), "the pose error must decrease monotonically"
