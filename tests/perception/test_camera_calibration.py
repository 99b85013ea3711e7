import dataclasses

import numpy as np
import pytest

from hardware.charuco_board import CharucoBoardConfig
from hardware.sim import shapes
from hardware.sim.camera import CameraConfig, CameraNoise, SimCamera, StaticScene
from hardware.sim.shapes import Surface, SurfaceMesh
from perception.camera_calibration import CalibrationConfig, calibrate_camera, fit_depth_plane

TRANSLATION_TOLERANCE_M = 0.0015
ROTATION_TOLERANCE_DEG = 0.25
BOARD = CharucoBoardConfig()
CENTRED = CharucoBoardConfig(center_m=(0.0, 0.0))  # in view of every camera of CAMERAS
TABLE = shapes.table((1.6, 1.2))
CAMERAS = {
    "default": CameraConfig(),
    "higher, tilted, 848x480": CameraConfig(
        width=848,
        height=480,
        fov_x_deg=69.0,
        fov_y_deg=42.0,
        position=(0.15, -0.35, 1.25),
        target=(0.0, 0.0, 0.0),
    ),
    "lower, tilted, 424x240": CameraConfig(
        width=424,
        height=240,
        fov_x_deg=69.0,
        fov_y_deg=42.0,
        position=(-0.1, 0.15, 0.85),
        target=(0.0, 0.0, 0.0),
    ),
}
SMALL = CameraConfig(width=480, height=360)  # the default view at a test-size resolution


def _frames(camera, board=BOARD, surfaces=(TABLE,), count=1, seed=0):
    """``count`` frames (different noise) of a camera that sees ``board`` on the table."""
    frames = []
    for k in range(count):
        config = dataclasses.replace(camera, board=board)
        sim = SimCamera(config, StaticScene(tuple(surfaces), time=0.05 * k), seed=seed)
        sim.connect()
        frames.append(sim.read())
    return frames


def _errors(pose, camera):
    truth = camera.camera_to_world
    found = pose.camera_to_world
    relative = found[:3, :3].T @ truth[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(relative) - 1.0) / 2.0, -1.0, 1.0)))
    return np.linalg.norm(found[:3, 3] - truth[:3, 3]), angle


@pytest.mark.parametrize("name", CAMERAS)
def test_the_calibration_recovers_the_simulated_camera_pose(name):
    camera = CAMERAS[name]
    result = calibrate_camera(_frames(camera, CENTRED), CENTRED)
    assert result.accepted, result.refusal
    translation, rotation = _errors(result.pose, camera)
    print(f"{name}: {translation * 1e3:.3f} mm, {rotation:.4f} deg, {result.corners} corners")
    assert translation < TRANSLATION_TOLERANCE_M
    assert rotation < ROTATION_TOLERANCE_DEG
    assert result.corners >= 20 and result.board_corners == 24
    assert result.reprojection_px < 0.5
    assert 0.0005 < result.plane.residual_m < 0.0015  # the sensor's 1 mm depth noise
    # the frames' own pose is never read
    moved = [dataclasses.replace(f, camera_to_world=np.eye(4)) for f in _frames(camera, CENTRED)]
    np.testing.assert_allclose(
        calibrate_camera(moved, CENTRED).pose.camera_to_world, result.pose.camera_to_world
    )


def test_the_depth_refinement_tightens_the_tilt_of_pnp_alone():
    camera = CAMERAS["lower, tilted, 424x240"]
    frames = _frames(camera, CENTRED)
    refined = calibrate_camera(frames, CENTRED)
    alone = calibrate_camera(frames, CENTRED, CalibrationConfig(refine_with_depth=False))
    assert _errors(refined.pose, camera)[1] < _errors(alone.pose, camera)[1] / 2


def test_several_frames_are_averaged():
    result = calibrate_camera(_frames(CAMERAS["default"], count=3), BOARD)
    assert result.accepted and result.frames == 3
    assert _errors(result.pose, CAMERAS["default"])[0] < TRANSLATION_TOLERANCE_M


def test_a_board_mostly_out_of_view_is_refused_and_one_in_view_is_not():
    camera = SMALL
    hidden = dataclasses.replace(BOARD, center_m=(0.78, 0.6))
    refused = calibrate_camera(_frames(camera, hidden), hidden)
    assert not refused.accepted and "corners detected" in refused.refusal
    assert refused.corners < CalibrationConfig().min_corners
    seen = calibrate_camera(_frames(camera), BOARD)
    assert seen.accepted
    at = seen.corners
    assert calibrate_camera(_frames(camera), BOARD, CalibrationConfig(min_corners=at)).accepted
    too_many = CalibrationConfig(min_corners=at + 1)
    assert "corners detected" in calibrate_camera(_frames(camera), BOARD, too_many).refusal


def test_a_wrongly_measured_board_is_refused_by_the_depth_plane():
    camera = SMALL
    frames = _frames(camera)
    measured_wrong = dataclasses.replace(BOARD, square_m=BOARD.square_m * 1.05, marker_m=0.043)
    refused = calibrate_camera(frames, measured_wrong)
    assert not refused.accepted and "mm from the table's depth plane" in refused.refusal
    assert refused.distance_difference_m > 0.04  # 5 % of the 1 m distance
    assert abs(calibrate_camera(frames, BOARD).distance_difference_m) < 0.003


def _tilted_table(degrees):
    """The table turned about the board's centre line: depth disagrees with the board's plane."""
    vertices = TABLE.vertices.copy()
    slope = np.tan(np.radians(degrees))
    vertices[:, 2] = (vertices[:, 0] - BOARD.center_m[0]) * slope
    normal = np.array([-slope, 0.0, 1.0]) / np.hypot(slope, 1.0)
    return SurfaceMesh(vertices, TABLE.faces, np.tile(normal, (4, 1)), Surface.TABLE)


def test_a_depth_plane_tilted_against_the_board_is_refused_and_a_level_one_is_not():
    camera = SMALL
    tilted = calibrate_camera(_frames(camera, surfaces=(_tilted_table(4.0),)), BOARD)
    assert not tilted.accepted and "deg apart" in tilted.refusal
    assert 3.0 < tilted.normal_angle_deg < 5.0
    level = calibrate_camera(_frames(camera, surfaces=(_tilted_table(0.0),)), BOARD)
    assert level.accepted and level.normal_angle_deg < 1.0


def test_noisy_depth_and_a_poor_reprojection_are_refused_at_their_thresholds():
    camera = SMALL
    noisy = dataclasses.replace(camera, noise=CameraNoise(depth_std=0.004))
    result = calibrate_camera(_frames(noisy), BOARD)
    assert not result.accepted and "plane residual" in result.refusal
    frames = _frames(camera)
    good = calibrate_camera(frames, BOARD)
    assert good.accepted
    strict = CalibrationConfig(max_reprojection_px=good.reprojection_px * 0.9)
    assert "reprojection error" in calibrate_camera(frames, BOARD, strict).refusal
    lenient = CalibrationConfig(max_reprojection_px=good.reprojection_px * 1.1)
    assert calibrate_camera(frames, BOARD, lenient).accepted


def test_the_table_plane_ignores_what_lies_on_the_table():
    box = shapes.table((0.4, 0.3), center=(-0.2, -0.1))
    raised = SurfaceMesh(box.vertices + [0, 0, 0.05], box.faces, box.normals, Surface.FABRIC)
    camera = dataclasses.replace(SMALL, noise=CameraNoise.noiseless())
    plane = fit_depth_plane(_frames(camera, surfaces=(raised, TABLE)))
    np.testing.assert_allclose(plane.normal, [0.0, 0.0, -1.0], atol=1e-6)
    assert plane.offset == pytest.approx(1.0, abs=1e-6)
    assert 0.7 < plane.inlier_fraction < 0.95


def test_calibration_configs_are_validated():
    with pytest.raises(ValueError, match="min_corners"):
        CalibrationConfig(min_corners=3)
    with pytest.raises(ValueError, match="max_plane_residual_m"):
        CalibrationConfig(max_plane_residual_m=0.0)
    with pytest.raises(ValueError, match="at least one frame"):
        calibrate_camera([], BOARD)
