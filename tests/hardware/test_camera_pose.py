"""CameraPose: the camera-to-table pose a calibration writes, round-tripped through its matrix."""

import math

import numpy as np
import pytest

from hardware.cell import CameraPose
from hardware.sim.camera import look_at


@pytest.mark.parametrize(
    ("position", "target"),
    [
        ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0)),  # straight down: a half turn about x
        ((0.3, -0.2, 0.8), (0.05, 0.1, 0.0)),  # tilted
        ((0.0, 0.0, 1.0), (1e-4, 0.0, 0.0)),  # within a hair of a half turn
        ((0.5, 0.0, 0.2), (0.0, 0.0, 0.1)),  # almost horizontal
    ],
)
def test_pose_round_trips_through_its_matrix(position, target):
    transform = look_at(np.array(position), np.array(target), np.array([0.0, 1.0, 0.0]))
    pose = CameraPose.from_matrix(transform)
    np.testing.assert_allclose(pose.camera_to_world, transform, atol=1e-9)
    assert np.linalg.norm(pose.rotation_vector_rad) <= math.pi + 1e-9


def test_default_pose_is_one_metre_above_the_origin_looking_down():
    down = look_at(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(CameraPose().camera_to_world, down, atol=1e-12)


def test_identity_rotation_has_a_zero_vector():
    assert CameraPose.from_matrix(np.eye(4)).rotation_vector_rad == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"position_m": (0.0, math.nan, 1.0)}, "position_m must be 3 finite"),
        ({"rotation_vector_rad": (0.0, 1.0)}, "rotation_vector_rad must be 3 finite"),
    ],
)
def test_invalid_poses_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CameraPose(**kwargs)


def test_a_reflection_is_not_a_pose():
    with pytest.raises(ValueError, match="determinant"):
        CameraPose.from_matrix(np.diag([1.0, 1.0, -1.0, 1.0]))
