import dataclasses

import numpy as np
import pytest

from hardware.charuco_board import CharucoBoardConfig
from hardware.sim import shapes
from hardware.sim.camera import CameraConfig, CameraNoise, SimCamera, StaticScene, project
from hardware.sim.render import LABEL_FABRIC, LABEL_TABLE

BOARD = CharucoBoardConfig(center_m=(0.05, -0.02), yaw_deg=20.0)
CAMERA = CameraConfig(width=320, height=240, noise=CameraNoise.noiseless())
TABLE = shapes.table((1.6, 1.2))


def _render(config, surfaces=(TABLE,)):
    return SimCamera(config, StaticScene(tuple(surfaces))).render()


def _board_points(board, xy):
    """World points at board coordinates ``xy`` (m)."""
    xy = np.atleast_2d(xy)
    local = np.column_stack([xy, np.zeros(len(xy)), np.ones(len(xy))])
    return (board.board_to_world() @ local.T).T[:, :3]


def test_the_board_changes_only_the_colour_of_the_table_it_covers():
    plain = _render(CAMERA)
    boarded = _render(dataclasses.replace(CAMERA, board=BOARD))
    np.testing.assert_array_equal(boarded.depth, plain.depth)
    np.testing.assert_array_equal(boarded.labels, plain.labels)
    changed = (boarded.rgb != plain.rgb).any(axis=2)
    corners = _board_points(BOARD, [[-0.01, -0.01], [0.395, -0.01], [0.395, 0.285], [-0.01, 0.285]])
    uv, _ = project(corners, CAMERA.intrinsics, CAMERA.camera_to_world)
    rows, columns = np.nonzero(changed)
    assert changed.sum() > 0.05 * changed.size
    assert columns.min() >= uv[:, 0].min() - 1 and columns.max() <= uv[:, 0].max() + 1
    assert rows.min() >= uv[:, 1].min() - 1 and rows.max() <= uv[:, 1].max() + 1


def test_black_and_white_squares_appear_where_the_board_pose_puts_them():
    result = _render(dataclasses.replace(CAMERA, board=BOARD))
    s = BOARD.square_m
    # the top-left square is black, its right neighbour white with a marker, the margin white
    black = _board_points(BOARD, [[0.5 * s, 0.5 * s], [2.5 * s, 0.5 * s], [1.5 * s, 1.5 * s]])
    white = _board_points(BOARD, [[1.5 * s, 0.06 * s], [0.5 * s, 1.5 * s], [-0.005, 2.5 * s]])
    grey = result.rgb.mean(axis=2)
    for points, bright in ((black, False), (white, True)):
        uv, _ = project(points, CAMERA.intrinsics, CAMERA.camera_to_world)
        values = grey[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)]
        assert ((values > 180) if bright else (values < 60)).all(), values


def test_the_fabric_and_the_robot_hide_the_board():
    cloth = shapes.fabric(
        _board_points(BOARD, [[0.0, 0.0], [0.2, 0.0], [0.2, 0.2], [0.0, 0.2]]) + [0, 0, 0.01],
        np.array([[0, 1, 2], [0, 2, 3]]),
        np.zeros((4, 2)),
    )
    config = dataclasses.replace(CAMERA, board=BOARD)
    with_board = _render(config, (cloth, TABLE))
    without = _render(CAMERA, (cloth, TABLE))
    on_fabric = with_board.labels == LABEL_FABRIC
    assert on_fabric.sum() > 100
    np.testing.assert_array_equal(with_board.rgb[on_fabric], without.rgb[on_fabric])
    assert (with_board.rgb[with_board.labels == LABEL_TABLE] != 0).any()


def test_board_configs_are_validated():
    with pytest.raises(ValueError, match="marker_m"):
        CharucoBoardConfig(square_m=0.04, marker_m=0.04)
    with pytest.raises(ValueError, match="dictionary"):
        CharucoBoardConfig(dictionary="DICT_3X3")
    with pytest.raises(ValueError, match="needs 60"):
        CharucoBoardConfig(squares=(11, 11), dictionary="DICT_4X4_50")
    with pytest.raises(ValueError, match="squares"):
        CharucoBoardConfig(squares=(1, 5))
