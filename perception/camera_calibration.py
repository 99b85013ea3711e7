"""Camera-to-table calibration from a ChArUco board lying on the table and the table's depth.

:func:`calibrate_camera` finds a camera's pose in the table frame Σw from RGB-D frames of a
:class:`~hardware.charuco_board.CharucoBoardConfig` lying at a known pose on the table. It uses
only what the frames measure, their pixels, depth and intrinsics, never their
``camera_to_world`` (which is what is being calibrated):

1. the ChArUco corners are detected in each frame's colour image (:func:`detect_board`) and
   averaged per corner over the frames;
2. the board's pose in the camera frame follows by ``solvePnP`` with the frames' intrinsics
   (the planar IPPE solution refined by Levenberg-Marquardt); its reprojection error is the RMS
   pixel distance of every detection to its corner's projection;
3. independently, the table plane is fitted in the camera frame to the depth returns by RANSAC
   and least squares on the inliers (:func:`fit_depth_plane`), so the fabric, pads and arms on
   or above the table do not bias it; its residual is the RMS distance of the inliers;
4. the two must agree: the angle between the board's normal from PnP and the plane's normal,
   and the difference of the camera's distance to either plane, are checked;
5. with ``refine_with_depth``, the board is laid onto the depth plane (turned about its centre
   onto the plane's normal, slid along the ray through its centre onto the plane) and then only
   its yaw and position within that plane are fitted to the corners again by least squares on
   the reprojection error: the depth fixes the tilt and the distance, which PnP on a board that
   fills a small part of the image measures worst, and the image fixes the rest;
6. the camera's pose is the board's known pose on the table composed with the inverse of the
   board's pose in the camera frame.

A calibration that fails any check of :class:`CalibrationConfig` is refused: the result carries
the reason and the caller must not use its pose.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from hardware.cell import CameraPose
from hardware.charuco_board import CharucoBoardConfig
from hardware.interfaces import CameraIntrinsics, RgbdFrame
from perception.pointcloud import pixel_rays
from perception.segmentation import fit_plane_ransac


@dataclass(frozen=True)
class CalibrationConfig:
    """The checks a calibration must pass, and how the table plane is fitted.

    Attributes:
        min_corners: fewest ChArUco corners (over all frames) to compute a pose from.
        max_reprojection_px: largest RMS reprojection error of the corners, pixels.
        max_plane_residual_m: largest RMS distance of the depth plane's inliers, metres.
        max_normal_angle_deg: largest angle between the board's normal (PnP) and the depth
            plane's normal, degrees.
        max_distance_difference_m: largest difference between the camera's distance to the
            board's plane (PnP) and to the depth plane, metres.
        plane_threshold_m: RANSAC inlier distance of the depth plane, metres.
        plane_iterations: RANSAC hypotheses.
        plane_sample_points: depth returns sampled per frame for the plane fit.
        refine_with_depth: take the tilt and distance from the depth plane (see the module).
        seed: seed of the depth sampling and RANSAC.
    """

    min_corners: int = 10
    max_reprojection_px: float = 1.0
    max_plane_residual_m: float = 0.0025
    max_normal_angle_deg: float = 1.5
    max_distance_difference_m: float = 0.01
    plane_threshold_m: float = 0.005
    plane_iterations: int = 200
    plane_sample_points: int = 20000
    refine_with_depth: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if self.min_corners < 4:
            raise ValueError(f"min_corners must be >= 4 (a pose needs 4), got {self.min_corners}")
        for name in (
            "max_reprojection_px",
            "max_plane_residual_m",
            "max_normal_angle_deg",
            "max_distance_difference_m",
            "plane_threshold_m",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.plane_iterations < 1 or self.plane_sample_points < 3:
            raise ValueError(
                "need plane_iterations >= 1 and plane_sample_points >= 3, got "
                f"{self.plane_iterations}, {self.plane_sample_points}"
            )


@dataclass(frozen=True)
class BoardDetection:
    """The ChArUco corners found in one image.

    Attributes:
        ids: (K,) the corners' ids (indices into the board's chessboard corners).
        points: (K, 2) their pixel coordinates ``(u, v)`` (pixel centres at integers).
    """

    ids: np.ndarray
    points: np.ndarray


@dataclass(frozen=True)
class DepthPlane:
    """The table plane fitted to depth, in the camera frame: ``normal · p = -offset``.

    Attributes:
        normal: (3,) unit normal pointing towards the camera.
        offset: the camera's distance to the plane, metres (> 0).
        residual_m: RMS distance of the inliers to the plane, metres.
        inlier_fraction: fraction of the sampled returns within the RANSAC threshold.
    """

    normal: np.ndarray
    offset: float
    residual_m: float
    inlier_fraction: float


@dataclass(frozen=True)
class CalibrationResult:
    """A calibration and its checks.

    Attributes:
        refusal: why the calibration is refused; empty when it is accepted.
        pose: the camera's pose in Σw; None when too few corners were found to compute one.
        frames: frames used.
        corners: distinct board corners detected (over all frames).
        board_corners: corners the board has.
        reprojection_px: RMS reprojection error of the corners, pixels (NaN without a pose).
        plane: the table plane fitted to depth (None when the frames have too few returns).
        normal_angle_deg: angle between the board's normal (PnP) and the depth plane's, degrees.
        distance_difference_m: camera-to-board-plane distance (PnP) minus camera-to-depth-plane
            distance, metres.
    """

    refusal: str
    pose: CameraPose | None
    frames: int
    corners: int
    board_corners: int
    reprojection_px: float = math.nan
    plane: DepthPlane | None = None
    normal_angle_deg: float = math.nan
    distance_difference_m: float = math.nan

    @property
    def accepted(self) -> bool:
        """Whether every check passed (the pose may be used)."""
        return not self.refusal

    def report_lines(self) -> list[str]:
        """The calibration's report, one measurement per line."""
        lines = [
            f"frames          {self.frames}",
            f"corners         {self.corners} of {self.board_corners}",
            f"reprojection    {self.reprojection_px:.3f} px RMS",
        ]
        if self.plane is not None:
            lines.append(
                f"table plane     residual {self.plane.residual_m * 1e3:.2f} mm RMS, "
                f"{self.plane.inlier_fraction * 100:.0f} % of the returns on it, "
                f"camera {self.plane.offset:.4f} m from it"
            )
            lines.append(
                f"PnP vs depth    normals {self.normal_angle_deg:.3f} deg apart, distance "
                f"{self.distance_difference_m * 1e3:+.2f} mm"
            )
        if self.pose is not None:
            position = ", ".join(f"{v:.4f}" for v in self.pose.position_m)
            rotation = ", ".join(f"{v:.5f}" for v in self.pose.rotation_vector_rad)
            lines.append(f"camera position [{position}] m in the table frame")
            lines.append(f"camera rotation [{rotation}] rad (axis-angle, camera to table)")
        lines.append("result          " + ("accepted" if self.accepted else "refused"))
        return lines


def detect_board(rgb: np.ndarray, board: CharucoBoardConfig) -> BoardDetection:
    """The ChArUco corners of ``board`` in an (H, W, 3) uint8 RGB image (none: K = 0).

    The detector's corners are refined once more by :func:`cv2.cornerSubPix` in a window of
    about an eighth of the corners' spacing: OpenCV's ``CharucoDetector`` leaves them half a
    pixel off in both axes, which biases the pose by half a pixel's footprint on the table.
    """
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    detector = cv2.aruco.CharucoDetector(board.opencv_board())
    corners, ids, _, _ = detector.detectBoard(grey)
    if ids is None or len(ids) == 0:
        return BoardDetection(np.zeros(0, dtype=np.int64), np.zeros((0, 2)))
    corners = corners.reshape(-1, 1, 2).astype(np.float32)
    if len(corners) >= 2:
        half = int(np.clip(round(_corner_spacing_px(corners.reshape(-1, 2)) / 8.0), 2, 6))
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
        cv2.cornerSubPix(grey, corners, (half, half), (-1, -1), criteria)
    return BoardDetection(ids.reshape(-1).astype(np.int64), corners.reshape(-1, 2).astype(float))


def _corner_spacing_px(points: np.ndarray) -> float:
    """Median distance from each corner to its nearest neighbour, pixels."""
    distances = np.linalg.norm(points[:, None] - points[None], axis=2)
    np.fill_diagonal(distances, np.inf)
    return float(np.median(distances.min(axis=1)))


def fit_depth_plane(
    frames: Sequence[RgbdFrame], config: CalibrationConfig | None = None
) -> DepthPlane:
    """The dominant plane of the frames' depth returns in the camera frame (the table).

    Raises:
        ValueError: the frames have fewer than 3 depth returns.
    """
    config = config or CalibrationConfig()
    rng = np.random.default_rng(config.seed)
    samples = []
    for frame in frames:
        depth = np.asarray(frame.depth).reshape(-1)
        returns = np.flatnonzero(np.isfinite(depth) & (depth > 0.0))
        count = min(len(returns), config.plane_sample_points)
        picked = returns[rng.choice(len(returns), count, replace=False)]
        rays = pixel_rays(frame.intrinsics).reshape(-1, 3)[picked]
        samples.append(rays * depth[picked].astype(np.float64)[:, None])
    points = np.concatenate(samples) if samples else np.zeros((0, 3))
    if len(points) < 3:
        raise ValueError("the frames have fewer than 3 depth returns; cannot fit the table plane")
    plane, inliers = fit_plane_ransac(
        points, config.plane_threshold_m, config.plane_iterations, rng
    )
    normal, offset = plane.normal, plane.offset
    if offset < 0:  # the camera (the origin) lies on the side the normal points to
        normal, offset = -normal, -offset
    distances = points[inliers] @ normal + offset
    return DepthPlane(
        normal, float(offset), float(np.sqrt(np.mean(distances**2))), float(inliers.mean())
    )


def calibrate_camera(
    frames: Sequence[RgbdFrame],
    board: CharucoBoardConfig,
    config: CalibrationConfig | None = None,
) -> CalibrationResult:
    """The camera's pose in Σw from frames of ``board`` lying at its pose on the table.

    Args:
        frames: RGB-D frames of one camera that has not moved, with its intrinsics (their
            ``camera_to_world`` is not read).
        board: the board and its pose on the table.
        config: the checks and the plane fit.

    Returns:
        The calibration; check :attr:`CalibrationResult.accepted` before using its pose.

    Raises:
        ValueError: no frames, or frames of different intrinsics.
    """
    config = config or CalibrationConfig()
    frames = list(frames)
    if not frames:
        raise ValueError("calibrate_camera needs at least one frame")
    intrinsics = frames[0].intrinsics
    if any(frame.intrinsics != intrinsics for frame in frames):
        raise ValueError("the frames must all come from one camera with the same intrinsics")
    opencv_board = board.opencv_board()
    object_points = np.asarray(opencv_board.getChessboardCorners(), dtype=float)
    detections = [detect_board(frame.rgb, board) for frame in frames]
    ids, image_points = _mean_corners(detections)
    counts = {"frames": len(frames), "corners": len(ids), "board_corners": len(object_points)}
    if len(ids) < config.min_corners:
        return CalibrationResult(
            f"{len(ids)} board corners detected, fewer than the {config.min_corners} needed "
            "(is the whole board in view, flat and lit?)",
            None,
            **counts,
        )
    rotation, translation = _board_pose(object_points[ids], image_points, intrinsics)
    reprojection = _reprojection_rms(detections, object_points, rotation, translation, intrinsics)
    plane = fit_depth_plane(frames, config)
    up = -rotation[:, 2]  # the board's z points into the table
    angle = math.degrees(math.acos(float(np.clip(up @ plane.normal, -1.0, 1.0))))
    difference = float(up @ -translation) - plane.offset
    if config.refine_with_depth:
        rotation, translation = _onto_plane(rotation, translation, plane, _board_centre(board))
        rotation, translation = _fit_in_plane(
            rotation, translation, plane, object_points[ids], image_points, intrinsics
        )
    board_to_camera = np.eye(4)
    board_to_camera[:3, :3], board_to_camera[:3, 3] = rotation, translation
    pose = CameraPose.from_matrix(board.board_to_world() @ np.linalg.inv(board_to_camera))
    refusal = _refusal(config, reprojection, plane, angle, difference)
    return CalibrationResult(
        refusal,
        pose,
        **counts,
        reprojection_px=reprojection,
        plane=plane,
        normal_angle_deg=angle,
        distance_difference_m=difference,
    )


def _mean_corners(detections: Sequence[BoardDetection]) -> tuple[np.ndarray, np.ndarray]:
    """Ids seen in any frame and each one's mean pixel position over the frames that saw it."""
    if not any(len(d.ids) for d in detections):
        return np.zeros(0, dtype=np.int64), np.zeros((0, 2))
    ids = np.concatenate([d.ids for d in detections])
    points = np.concatenate([d.points for d in detections])
    unique, inverse = np.unique(ids, return_inverse=True)
    sums = np.zeros((len(unique), 2))
    np.add.at(sums, inverse, points)
    return unique, sums / np.bincount(inverse)[:, None]


def _board_pose(
    object_points: np.ndarray, image_points: np.ndarray, intrinsics: CameraIntrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (3, 3) and translation (3,) of the board frame in the camera frame."""
    _, rvec, tvec = cv2.solvePnP(
        object_points, image_points, intrinsics.matrix, None, flags=cv2.SOLVEPNP_IPPE
    )
    rvec, tvec = cv2.solvePnPRefineLM(
        object_points, image_points, intrinsics.matrix, None, rvec, tvec
    )
    return cv2.Rodrigues(rvec)[0], tvec.reshape(3)


def _reprojection_rms(
    detections: Sequence[BoardDetection],
    object_points: np.ndarray,
    rotation: np.ndarray,
    translation: np.ndarray,
    intrinsics: CameraIntrinsics,
) -> float:
    """RMS pixel distance of every detection of every frame to its corner's projection."""
    ids = np.concatenate([d.ids for d in detections])
    points = np.concatenate([d.points for d in detections])
    projected, _ = cv2.projectPoints(
        object_points[ids], cv2.Rodrigues(rotation)[0], translation, intrinsics.matrix, None
    )
    return float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - points) ** 2, axis=1))))


def _board_centre(board: CharucoBoardConfig) -> np.ndarray:
    """(3,) the centre of the squares in the board frame."""
    width, height = board.size_m
    return np.array([width / 2.0, height / 2.0, 0.0])


def _onto_plane(
    rotation: np.ndarray, translation: np.ndarray, plane: DepthPlane, centre: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The board pose turned about its centre onto the plane's normal, slid onto the plane."""
    up = -rotation[:, 2]
    axis = np.cross(up, plane.normal)
    sine, cosine = float(np.linalg.norm(axis)), float(up @ plane.normal)
    turn = np.eye(3)
    if sine > 1e-12:
        turn = cv2.Rodrigues(axis / sine * math.atan2(sine, cosine))[0]
    rotation = turn @ rotation
    seen = rotation @ centre + translation  # (turning about the centre keeps it in place)
    ray = seen / np.linalg.norm(seen)
    seen = ray * (-plane.offset / float(plane.normal @ ray))
    return rotation, seen - rotation @ centre


def _fit_in_plane(
    rotation: np.ndarray,
    translation: np.ndarray,
    plane: DepthPlane,
    object_points: np.ndarray,
    image_points: np.ndarray,
    intrinsics: CameraIntrinsics,
) -> tuple[np.ndarray, np.ndarray]:
    """The board's yaw about the plane's normal and its shift within the plane, refitted."""
    normal = plane.normal
    across = np.cross(normal, rotation[:, 0])
    along = np.cross(across, normal)
    across /= np.linalg.norm(across)
    along /= np.linalg.norm(along)

    def pose(parameters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        turn = cv2.Rodrigues(normal * parameters[0])[0]
        return turn @ rotation, translation + parameters[1] * along + parameters[2] * across

    def residuals(parameters: np.ndarray) -> np.ndarray:
        turned, shifted = pose(parameters)
        camera = object_points @ turned.T + shifted
        u = intrinsics.fx * camera[:, 0] / camera[:, 2] + intrinsics.cx
        v = intrinsics.fy * camera[:, 1] / camera[:, 2] + intrinsics.cy
        return np.concatenate([u - image_points[:, 0], v - image_points[:, 1]])

    # the yaw about the normal moves a point by about its distance from the centre per radian
    return pose(least_squares(residuals, np.zeros(3), x_scale=[0.1, 0.01, 0.01]).x)


def _refusal(
    config: CalibrationConfig,
    reprojection: float,
    plane: DepthPlane,
    angle: float,
    difference: float,
) -> str:
    """Why a calibration with these measurements is refused ('' when it is not)."""
    if reprojection > config.max_reprojection_px:
        return (
            f"reprojection error {reprojection:.2f} px exceeds {config.max_reprojection_px} px "
            "(blurred or badly lit board, or wrong intrinsics)"
        )
    if plane.residual_m > config.max_plane_residual_m:
        return (
            f"table plane residual {plane.residual_m * 1e3:.2f} mm exceeds "
            f"{config.max_plane_residual_m * 1e3:g} mm (the table is not flat, or the depth "
            "is noisy)"
        )
    if angle > config.max_normal_angle_deg:
        return (
            f"the board's plane and the table's depth plane are {angle:.2f} deg apart, more than "
            f"{config.max_normal_angle_deg:g} deg (is the board lying flat on the table?)"
        )
    if abs(difference) > config.max_distance_difference_m:
        return (
            f"the board's plane is {difference * 1e3:+.1f} mm from the table's depth plane, more "
            f"than {config.max_distance_difference_m * 1e3:g} mm (are the square and marker "
            "sizes those printed, and is the board flat on the table?)"
        )
    return ""
