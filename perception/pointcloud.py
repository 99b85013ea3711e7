"""The segmented point cloud ``Q^SEG``: back-projection, masking, denoising and centralisation.

An :class:`~hardware.interfaces.RgbdFrame` is back-projected with its pinhole intrinsics and its
camera-to-world extrinsics into Σw (z up, table top at z = 0). The fabric mask of a
:mod:`perception.segmentation` segmenter selects the fabric pixels; statistical outlier removal
drops flying pixels at the fabric's edges, voxel down-sampling bounds the size, and the cloud is
centralised: shifted so that its xy centroid is the origin of a local frame whose axes and z are
those of Σw (heights above the table are kept, so a flat panel stays at z ≈ 0). The
:class:`Centralisation` returned with the cloud maps anything predicted in the local frame (the
mesh of the GAT) back to Σw.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from hardware.interfaces import CameraIntrinsics, RgbdFrame
from perception.neighbours import GridIndex


def pixel_rays(intrinsics: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame rays through every pixel centre, scaled to unit optical depth.

    The array is cached per intrinsics and read-only.
    """
    return _pixel_rays(intrinsics)


@lru_cache(maxsize=8)
def _pixel_rays(intrinsics: CameraIntrinsics) -> np.ndarray:
    u = np.arange(intrinsics.width, dtype=np.float64)
    v = np.arange(intrinsics.height, dtype=np.float64)
    uu, vv = np.meshgrid(u, v)
    x = (uu - intrinsics.cx) / intrinsics.fx
    y = (vv - intrinsics.cy) / intrinsics.fy
    rays = np.stack([x, y, np.ones_like(x)], axis=-1)
    rays.flags.writeable = False
    return rays


def backproject(frame: RgbdFrame, mask: np.ndarray | None = None) -> np.ndarray:
    """(M, 3) world points of the pixels in ``mask`` (all pixels when None) that have a return.

    Only the selected pixels are read and transformed (the fabric is a fraction of the frame).
    """
    depth = np.asarray(frame.depth).reshape(-1)
    if mask is None:
        pixels = np.arange(depth.size)
    else:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != frame.depth.shape:
            raise ValueError(
                f"mask must have the frame's shape {frame.depth.shape}, got {mask.shape}"
            )
        pixels = np.flatnonzero(mask)
    along = depth[pixels].astype(np.float64)
    returns = np.isfinite(along) & (along > 0.0)
    pixels, along = pixels[returns], along[returns]
    camera = pixel_rays(frame.intrinsics).reshape(-1, 3)[pixels] * along[:, None]
    return camera_to_world_points(camera, frame.camera_to_world)


def camera_to_world_points(points: np.ndarray, camera_to_world: np.ndarray) -> np.ndarray:
    """Transform (..., 3) camera-frame points into Σw."""
    transform = np.asarray(camera_to_world, dtype=np.float64)
    return points @ transform[:3, :3].T + transform[:3, 3]


def project(
    points: np.ndarray, intrinsics: CameraIntrinsics, camera_to_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Project (M, 3) world points into the image.

    Returns:
        ``(uv, depth)``: (M, 2) pixel coordinates ``(u, v)`` (column, row; pixel centres are
        integers) and (M,) depths along the optical axis in metres.
    """
    transform = np.asarray(camera_to_world, dtype=np.float64)
    rotation, translation = transform[:3, :3], transform[:3, 3]
    camera = (np.asarray(points, dtype=np.float64) - translation) @ rotation
    z = camera[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.fx * camera[:, 0] / z + intrinsics.cx
        v = intrinsics.fy * camera[:, 1] / z + intrinsics.cy
    return np.column_stack([u, v]), z


def remove_statistical_outliers(
    points: np.ndarray, neighbours: int = 12, std_ratio: float = 2.0
) -> np.ndarray:
    """Boolean keep-mask of the points whose mean neighbour distance is not an outlier.

    A point is dropped when its mean distance to its ``neighbours`` nearest neighbours exceeds the
    mean of that statistic over the cloud by more than ``std_ratio`` standard deviations (the
    usual statistical outlier filter).
    """
    if neighbours < 1 or std_ratio <= 0.0:
        raise ValueError(
            f"neighbours must be >= 1 and std_ratio > 0, got {neighbours}, {std_ratio}"
        )
    points = np.asarray(points, dtype=np.float64)
    if len(points) <= neighbours:
        return np.ones(len(points), dtype=bool)
    distances, _ = GridIndex(points, neighbours + 1).query(points, neighbours + 1)
    mean_distance = distances[:, 1:].mean(axis=1)
    limit = mean_distance.mean() + std_ratio * mean_distance.std()
    return mean_distance <= limit


def voxel_downsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Centroids of the points in each occupied cubic voxel of edge ``voxel_size`` metres.

    The voxels are ordered by their integer coordinates, so the result is deterministic.
    """
    if voxel_size <= 0.0:
        raise ValueError(f"voxel_size must be > 0 m, got {voxel_size}")
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return points.reshape(0, 3)
    return _centroids(points, *_voxel_keys(points, voxel_size))


def bounded_downsample(points: np.ndarray, voxel_size: float, max_points: int) -> np.ndarray:
    """Voxel down-sampling that never returns more than ``max_points`` points.

    The voxel edge starts at ``voxel_size`` and grows by 25 % until the cloud fits (only the
    occupied voxels are counted on the way; the centroids are computed once, at the last edge).
    """
    if max_points < 1:
        raise ValueError(f"max_points must be >= 1, got {max_points}")
    if voxel_size <= 0.0:
        raise ValueError(f"voxel_size must be > 0 m, got {voxel_size}")
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return points.reshape(0, 3)
    size = voxel_size
    keys = _voxel_keys(points, size)
    while _occupied_voxels(*keys) > max_points:
        size *= 1.25
        keys = _voxel_keys(points, size)
    return _centroids(points, *keys)


def _voxel_keys(points: np.ndarray, voxel_size: float) -> tuple[np.ndarray, int]:
    """(M,) one row-major integer per point's voxel, and the number of cells of the grid."""
    keys = np.floor(points.T / voxel_size).astype(np.int64)  # (3, M): each axis contiguous
    keys -= keys.min(axis=1, keepdims=True)
    extent = keys.max(axis=1) + 1
    # row-major order: sorting these integers is sorting the coordinates lexicographically
    return (keys[0] * extent[1] + keys[1]) * extent[2] + keys[2], int(np.prod(extent))


def _counted_directly(linear: np.ndarray, cells: int) -> bool:
    """Whether the grid is small enough to count its voxels with one bincount over all cells."""
    return cells <= max(4 * len(linear), 1 << 20)


def _occupied_voxels(linear: np.ndarray, cells: int) -> int:
    """Number of distinct voxels among the keys of :func:`_voxel_keys`."""
    if _counted_directly(linear, cells):
        return int(np.count_nonzero(np.bincount(linear)))
    return len(np.unique(linear))


def _centroids(points: np.ndarray, linear: np.ndarray, cells: int) -> np.ndarray:
    """Centroids of the points of each voxel, in the voxels' key order."""
    if _counted_directly(linear, cells):
        counts = np.bincount(linear)
        occupied = np.flatnonzero(counts)
        inverse = np.cumsum(counts > 0)[linear] - 1
        counts = counts[occupied]
    else:
        _, inverse, counts = np.unique(linear, return_inverse=True, return_counts=True)
    sums = np.column_stack(
        [np.bincount(inverse, weights=points[:, k], minlength=len(counts)) for k in range(3)]
    )
    return sums / counts[:, None]


@dataclass(frozen=True)
class Centralisation:
    """The shift between Σw and the centred local frame of a cloud: ``world = local + offset``.

    The local frame has the axes of Σw; ``offset`` is the cloud's xy centroid with z = 0, so
    heights above the table are the same in both frames.
    """

    offset: np.ndarray

    def __post_init__(self) -> None:
        offset = np.asarray(self.offset, dtype=np.float64).reshape(-1)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"offset must be a finite 3-vector, got {self.offset}")
        object.__setattr__(self, "offset", offset)

    @classmethod
    def of(cls, points: np.ndarray) -> Centralisation:
        """The centralisation of a world-frame cloud (its xy centroid; z stays)."""
        points = np.asarray(points, dtype=np.float64)
        if len(points) == 0:
            raise ValueError("cannot centralise an empty cloud")
        centre = points[:, :2].mean(axis=0)
        return cls(np.array([centre[0], centre[1], 0.0]))

    @property
    def world_from_local(self) -> np.ndarray:
        """The 4x4 homogeneous transform from the local frame to Σw."""
        transform = np.eye(4)
        transform[:3, 3] = self.offset
        return transform

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """World-frame (..., 3) points in the local frame."""
        return np.asarray(points, dtype=np.float64) - self.offset

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Local-frame (..., 3) points (e.g. a predicted mesh) in Σw."""
        return np.asarray(points, dtype=np.float64) + self.offset


@dataclass(frozen=True)
class CloudConfig:
    """How a masked frame becomes ``Q^SEG``.

    Attributes:
        outlier_neighbours: neighbours of the statistical outlier filter; 0 disables it.
        outlier_std_ratio: standard deviations above the mean neighbour distance that drop a point.
        voxel_size_m: starting voxel edge of the down-sampling, metres.
        max_points: upper bound on the number of points of the cloud.
        min_points: fewer fabric points than this is reported as an error (nothing to see).
    """

    outlier_neighbours: int = 12
    outlier_std_ratio: float = 2.5
    voxel_size_m: float = 0.005
    max_points: int = 6000
    min_points: int = 20

    def __post_init__(self) -> None:
        if self.outlier_neighbours < 0:
            raise ValueError(f"outlier_neighbours must be >= 0, got {self.outlier_neighbours}")
        if self.outlier_std_ratio <= 0.0:
            raise ValueError(f"outlier_std_ratio must be > 0, got {self.outlier_std_ratio}")
        if self.voxel_size_m <= 0.0:
            raise ValueError(f"voxel_size_m must be > 0, got {self.voxel_size_m}")
        if not 1 <= self.min_points <= self.max_points:
            raise ValueError(
                f"need 1 <= min_points <= max_points, got {self.min_points}, {self.max_points}"
            )


@dataclass(frozen=True)
class SegmentedCloud:
    """``Q^SEG``: the fabric points in the centred local frame and the way back to Σw.

    Attributes:
        points: (M, 3) fabric points in the local frame, metres.
        centralisation: maps local coordinates back to Σw.
    """

    points: np.ndarray
    centralisation: Centralisation

    @property
    def world_points(self) -> np.ndarray:
        """(M, 3) the same points in Σw."""
        return self.centralisation.to_world(self.points)


class EmptyCloudError(ValueError):
    """The mask left too few fabric points to build a cloud."""


def segmented_cloud(
    frame: RgbdFrame, mask: np.ndarray, config: CloudConfig | None = None
) -> SegmentedCloud:
    """Mask, denoise, down-sample and centralise a frame's fabric points into ``Q^SEG``.

    Raises:
        EmptyCloudError: fewer than ``config.min_points`` fabric points survive.
    """
    config = config or CloudConfig()
    points = backproject(frame, mask)
    if len(points) < config.min_points:
        raise EmptyCloudError(
            f"{len(points)} fabric points with depth; a cloud needs >= {config.min_points}"
        )
    sampled = bounded_downsample(points, config.voxel_size_m, config.max_points)
    if config.outlier_neighbours > 0:
        sampled = sampled[
            remove_statistical_outliers(
                sampled, config.outlier_neighbours, config.outlier_std_ratio
            )
        ]
    if len(sampled) < config.min_points:
        raise EmptyCloudError(
            f"{len(sampled)} fabric points after filtering; a cloud needs >= {config.min_points}"
        )
    centralisation = Centralisation.of(sampled)
    return SegmentedCloud(centralisation.to_local(sampled), centralisation)
