"""Fabric segmentation: the fabric mask of an RGB-D frame, without the pads and arms.

A :class:`Segmenter` maps an :class:`~hardware.interfaces.RgbdFrame` (and, optionally, the
arms' end-effector states) to a boolean fabric mask on the frame's pixel grid.

:class:`GeometricSegmenter` is the default and needs no weights:

1. Points sampled from the frame are back-projected into Σw and the table plane is fitted by
   RANSAC (:func:`fit_plane_ransac`); every pixel that can still be fabric (those in the bounding
   box of the fabric's colour, when colour is used) gets its height above that plane.
2. Colour, by one of two models (``colour_model``):

   * ``fabric_cluster`` (the default): the pixels are split into two chroma clusters (CIE Lab
     a*, b*, so shading and the weave texture matter little) by a 2-means seeded with the image
     border, which sees the table. The cluster that is not the table's is the fabric's. The pads
     and arm links are neutral coloured in the simulator and fall on the table's side; when the
     two clusters are closer than ``min_chroma_separation`` (a fabric the colour of the table),
     colour is ignored and the fabric is what rises above the plane by more than
     ``min_raised_height_m``.
   * ``table``: the table's colours are learned from the image border where it lies on the
     table plane (a histogram of Lab lightness and chroma, each bin grown by one), and fabric is
     every pixel whose colour the table does not show: a printed fabric keeps all its colours,
     and a fabric of the table's chroma but another lightness stays fabric. Where nothing but
     the table's colours is seen, the height cue above takes over.
3. Geometry: pixels higher than ``max_fabric_height_m`` above the table (the arm links) and the
   footprints of the pads at the given end-effector poses are removed.
4. Clean-up: a morphological opening removes specks, components smaller than
   ``min_component_fraction`` of the largest are dropped, and holes smaller than
   ``max_hole_px`` (depth dropouts, texture) are filled; the robot pixels of step 3 stay out.

:class:`Sam2Segmenter` prompts SAM2 with the geometric mask's box and interior points and then
removes the pads and arms the same way. ``sam2`` is an optional dependency that is imported only
when the segmenter is built; it never downloads anything: the checkpoint is a file the user
provides.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from hardware.interfaces import ArmState, RgbdFrame
from perception.background import BackgroundThread
from perception.pointcloud import pixel_rays


@runtime_checkable
class Segmenter(Protocol):
    """Anything that finds the fabric in a frame."""

    def segment(self, frame: RgbdFrame, arms: Sequence[ArmState] = ()) -> np.ndarray:
        """(H, W) boolean fabric mask of ``frame``.

        Args:
            frame: the RGB-D frame.
            arms: end-effector states whose pads are to be removed from the mask (may be empty).
        """


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


@dataclass(frozen=True)
class Plane:
    """The plane ``n · p + d = 0`` with unit normal ``n`` pointing up (``n_z > 0``)."""

    normal: np.ndarray
    offset: float

    def heights(self, points: np.ndarray) -> np.ndarray:
        """Signed distances of (..., 3) points above the plane, metres."""
        return np.asarray(points, dtype=np.float64) @ self.normal + self.offset

    @classmethod
    def through(cls, points: np.ndarray) -> Plane:
        """Least-squares plane through (M >= 3, 3) points."""
        centre = points.mean(axis=0)
        _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
        normal = vt[-1] / np.linalg.norm(vt[-1])
        if normal[2] < 0.0:
            normal = -normal
        return cls(normal, float(-normal @ centre))


def fit_plane_ransac(
    points: np.ndarray,
    threshold_m: float = 0.004,
    iterations: int = 200,
    rng: np.random.Generator | None = None,
) -> tuple[Plane, np.ndarray]:
    """Fit the dominant plane of a cloud by RANSAC, refined by least squares on its inliers.

    Args:
        points: (M >= 3, 3) points.
        threshold_m: inlier distance, metres.
        iterations: number of random 3-point hypotheses.
        rng: random generator (seeded for a deterministic fit).

    Returns:
        ``(plane, inliers)``: the plane and the (M,) boolean inlier mask of the refined plane.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) < 3:
        raise ValueError(f"a plane needs >= 3 points, got {len(points)}")
    if threshold_m <= 0.0 or iterations < 1:
        raise ValueError(
            f"need threshold_m > 0 and iterations >= 1, got {threshold_m}, {iterations}"
        )
    rng = rng or np.random.default_rng(0)
    triples = points[rng.integers(0, len(points), size=(iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    good = lengths > 1e-12
    if not good.any():
        raise ValueError("all sampled point triples are collinear; no plane")
    normals = normals[good] / lengths[good, None]
    offsets = -np.einsum("ij,ij->i", normals, triples[good, 0])
    counts = (np.abs(points @ normals.T + offsets) < threshold_m).sum(axis=0)
    best = int(np.argmax(counts))
    inliers = np.abs(points @ normals[best] + offsets[best]) < threshold_m
    plane = Plane.through(points[inliers])
    return plane, np.abs(plane.heights(points)) < threshold_m


@dataclass(frozen=True)
class PadFootprint:
    """Shape of the region removed around each pad, in the pad's frame (yaw about z).

    Attributes:
        size_m: ``(x, y)`` side lengths of a rectangular pad, or one number, the radius of a
            round pad, metres.
        margin_m: added on every side, metres.
    """

    size_m: tuple[float, float] | float = 0.035
    margin_m: float = 0.004

    def __post_init__(self) -> None:
        sizes = np.atleast_1d(np.asarray(self.size_m, dtype=float))
        if sizes.shape not in ((1,), (2,)) or np.any(sizes <= 0.0):
            raise ValueError(f"size_m must be a radius or (x, y) sides > 0, got {self.size_m}")
        if self.margin_m < 0.0:
            raise ValueError(f"margin_m must be >= 0, got {self.margin_m}")

    def contains(self, xy: np.ndarray, arm: ArmState) -> np.ndarray:
        """Whether the world (..., 2) points lie in the footprint of the pad of ``arm``."""
        xy = np.asarray(xy, dtype=np.float64)
        dx, dy = xy[..., 0] - arm.position[0], xy[..., 1] - arm.position[1]
        if np.ndim(self.size_m) == 0:
            return dx * dx + dy * dy <= (float(self.size_m) + self.margin_m) ** 2
        c, s = np.cos(arm.yaw), np.sin(arm.yaw)
        along = c * dx + s * dy
        across = -s * dx + c * dy
        half_x = self.size_m[0] / 2.0 + self.margin_m
        half_y = self.size_m[1] / 2.0 + self.margin_m
        return (np.abs(along) <= half_x) & (np.abs(across) <= half_y)


COLOUR_MODELS = ("fabric_cluster", "table")
"""The colour models of :class:`GeometricSegmenter` (see the module docstring)."""


@dataclass(frozen=True)
class GeometricSegmenterConfig:
    """Parameters of :class:`GeometricSegmenter` (see the module docstring for the steps).

    Attributes:
        plane_threshold_m: RANSAC inlier distance of the table plane, metres.
        plane_iterations: RANSAC hypotheses.
        plane_sample_points: points sampled from the frame for the plane fit.
        min_chroma_separation: Lab chroma distance below which colour is not used.
        min_raised_height_m: height above the table that marks fabric when colour is not used.
        max_fabric_height_m: anything higher above the table is not fabric (arm links).
        min_depth_height_m: anything further below the table plane is not fabric.
        pad: the region removed around each given end-effector.
        border_px: width of the image border whose colour seeds the table cluster (or, with
            the ``table`` colour model, whose pixels on the table plane model its colours).
        colour_model: ``fabric_cluster`` or ``table`` (see the module docstring).
        table_level_m: ``table`` model: border pixels this near the table plane are table.
        table_lightness_bin: ``table`` model: width of its lightness bins, Lab levels (a power
            of two).
        table_chroma_bin: ``table`` model: width of its a* and b* bins, Lab levels (a power
            of two).
        table_min_count: ``table`` model: border pixels a grown bin needs to be the table's.
        min_component_fraction: components smaller than this fraction of the largest are dropped.
        max_hole_px: holes in the mask up to this many pixels are filled.
        seed: seed of the RANSAC and colour sampling.
    """

    plane_threshold_m: float = 0.004
    plane_iterations: int = 100
    plane_sample_points: int = 2000
    min_chroma_separation: float = 10.0
    min_raised_height_m: float = 0.004
    max_fabric_height_m: float = 0.15
    min_depth_height_m: float = -0.01
    pad: PadFootprint = PadFootprint()
    border_px: int = 8
    colour_model: str = "fabric_cluster"
    table_level_m: float = 0.005
    table_lightness_bin: int = 8
    table_chroma_bin: int = 4
    table_min_count: int = 2
    min_component_fraction: float = 0.02
    max_hole_px: int = 50
    seed: int = 0

    def __post_init__(self) -> None:
        if self.plane_threshold_m <= 0.0:
            raise ValueError(f"plane_threshold_m must be > 0, got {self.plane_threshold_m}")
        if self.plane_iterations < 1 or self.plane_sample_points < 3:
            raise ValueError(
                "need plane_iterations >= 1 and plane_sample_points >= 3, got "
                f"{self.plane_iterations}, {self.plane_sample_points}"
            )
        if self.min_chroma_separation < 0.0:
            raise ValueError(
                f"min_chroma_separation must be >= 0, got {self.min_chroma_separation}"
            )
        if not self.min_depth_height_m < self.min_raised_height_m < self.max_fabric_height_m:
            raise ValueError(
                "need min_depth_height_m < min_raised_height_m < max_fabric_height_m, got "
                f"{self.min_depth_height_m}, {self.min_raised_height_m}, {self.max_fabric_height_m}"
            )
        if self.border_px < 1:
            raise ValueError(f"border_px must be >= 1, got {self.border_px}")
        if self.colour_model not in COLOUR_MODELS:
            raise ValueError(
                f"colour_model must be one of {', '.join(COLOUR_MODELS)}, got {self.colour_model!r}"
            )
        if not self.table_level_m > 0.0 or self.table_min_count < 1:
            raise ValueError(
                "need table_level_m > 0 and table_min_count >= 1, got "
                f"{self.table_level_m}, {self.table_min_count}"
            )
        for name in ("table_lightness_bin", "table_chroma_bin"):
            width = getattr(self, name)
            if not (1 <= width <= 128 and width & (width - 1) == 0):
                raise ValueError(f"{name} must be a power of two in [1, 128], got {width}")
        if not 0.0 <= self.min_component_fraction <= 1.0:
            raise ValueError(
                f"min_component_fraction must lie in [0, 1], got {self.min_component_fraction}"
            )
        if self.max_hole_px < 0:
            raise ValueError(f"max_hole_px must be >= 0, got {self.max_hole_px}")

    def with_round_pads(self, radius_m: float) -> GeometricSegmenterConfig:
        """This config removing round pads of ``radius_m`` (its footprint margin kept)."""
        return replace(self, pad=PadFootprint(radius_m, self.pad.margin_m))


Window = tuple[slice, slice]
"""Rows and columns of an image region; ``WHOLE_IMAGE`` is all of it."""

WHOLE_IMAGE: Window = (slice(None), slice(None))


@dataclass(frozen=True)
class SceneGeometry:
    """What the geometric cues know of a frame: the table plane and per-pixel heights and xy.

    Attributes:
        plane: the fitted table plane in Σw.
        heights: (h, w) height of each pixel's point above the plane in the measured window;
            NaN without depth.
        xy: (h, w, 2) world xy of each pixel's point in the window; where there is no depth,
            where its ray meets the table plane.
    """

    plane: Plane
    heights: np.ndarray
    xy: np.ndarray


def fit_table_plane(frame: RgbdFrame, config: GeometricSegmenterConfig) -> Plane:
    """The table plane of a frame, by RANSAC on depth returns sampled from the whole frame.

    Only the sampled points are back-projected in 3-D.

    Raises:
        ValueError: the frame has fewer than 3 depth returns.
    """
    depth = np.asarray(frame.depth).reshape(-1)
    returns = np.flatnonzero(np.isfinite(depth) & (depth > 0.0))
    if len(returns) < 3:
        raise ValueError("the frame has fewer than 3 depth returns; cannot fit the table plane")
    transform = np.asarray(frame.camera_to_world, dtype=np.float64)
    rays = pixel_rays(frame.intrinsics).reshape(-1, 3)
    rng = np.random.default_rng(config.seed)
    picked = returns[rng.choice(len(returns), min(len(returns), config.plane_sample_points), False)]
    along = depth[picked].astype(np.float64)[:, None]
    sample = (rays[picked] * along) @ transform[:3, :3].T + transform[:3, 3]
    plane, _ = fit_plane_ransac(sample, config.plane_threshold_m, config.plane_iterations, rng)
    return plane


def scene_geometry(frame: RgbdFrame, plane: Plane, window: Window = WHOLE_IMAGE) -> SceneGeometry:
    """Measure the pixels of ``window`` against the table ``plane`` (:func:`fit_table_plane`).

    A pixel's height above the plane and its world xy are linear in its depth along its ray,
    ``p = t + depth R r``, so each takes one multiply-add per pixel with ``r · Rᵀn`` and
    ``(R r)_xy``. Pixels without depth take the depth at which their ray meets the plane.
    """
    depth = np.asarray(frame.depth)[window].astype(np.float64)
    valid = np.isfinite(depth) & (depth > 0.0)
    transform = np.asarray(frame.camera_to_world, dtype=np.float64)
    rotation, origin = transform[:3, :3], transform[:3, 3]
    ray_x, ray_y = _world_ray_xy(frame.intrinsics, transform)
    rise = pixel_rays(frame.intrinsics)[window] @ (rotation.T @ plane.normal)  # height per metre
    base = float(plane.heights(origin))
    heights = np.where(valid, depth * rise + base, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        along = np.where(valid, depth, -base / rise)
    # x and y are stored as two planes (seen as an (h, w, 2) array): per-axis work stays contiguous
    planes = np.stack([origin[0] + along * ray_x[window], origin[1] + along * ray_y[window]])
    return SceneGeometry(plane, heights, planes.transpose(1, 2, 0))


def _world_ray_xy(intrinsics, camera_to_world: np.ndarray) -> np.ndarray:
    """(2, H, W) world x and y change per metre of depth along each pixel's ray (cached)."""
    return _world_ray_xy_of(intrinsics, np.asarray(camera_to_world, dtype=np.float64).tobytes())


@lru_cache(maxsize=8)
def _world_ray_xy_of(intrinsics, camera_to_world: bytes) -> np.ndarray:
    rotation = np.frombuffer(camera_to_world, dtype=np.float64).reshape(4, 4)[:2, :3]
    rays = pixel_rays(intrinsics)
    planes = np.stack([rays @ row for row in rotation])
    planes.flags.writeable = False
    return planes


def robot_mask(
    geometry: SceneGeometry, arms: Sequence[ArmState], config: GeometricSegmenterConfig
) -> np.ndarray:
    """(H, W) pixels of the pads (at the given poses) and of anything above the fabric's range."""
    mask = np.nan_to_num(geometry.heights, nan=0.0) > config.max_fabric_height_m
    for arm in arms:
        mask |= config.pad.contains(geometry.xy, arm)
    return mask


def clean_mask(mask: np.ndarray, config: GeometricSegmenterConfig) -> np.ndarray:
    """Open, drop small components and fill small holes of a boolean mask.

    The work is done on the mask's bounding box with a 2-pixel margin: everything outside it is
    background connected to the image border, so the result is the same as on the whole image.
    """
    mask = np.asarray(mask, dtype=bool)
    cleaned = np.zeros(mask.shape, dtype=bool)
    window = _bounding_window(mask, 2)
    if window is not None:
        cleaned[window] = _clean_window(mask[window], config)
    return cleaned


def _bounding_window(mask: np.ndarray, margin: int) -> Window | None:
    """The bounding box of a mask's pixels grown by ``margin`` (clipped), or None when empty."""
    rows, columns = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return None
    return (
        slice(max(rows[0] - margin, 0), min(rows[-1] + margin + 1, mask.shape[0])),
        slice(max(columns[0] - margin, 0), min(columns[-1] + margin + 1, mask.shape[1])),
    )


def _clean_window(mask: np.ndarray, config: GeometricSegmenterConfig) -> np.ndarray:
    """:func:`clean_mask` on a window whose border is background (or the image's border)."""
    kernel = np.ones((3, 3), np.uint8)
    opened = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, kernel)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    if count <= 1:
        return np.zeros(mask.shape, dtype=bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.zeros(count, dtype=bool)
    keep[1:] = areas >= config.min_component_fraction * areas.max()
    kept = keep[labels]
    holes_count, holes, hole_stats, _ = cv2.connectedComponentsWithStats(
        (~kept).astype(np.uint8), connectivity=4
    )
    small = np.zeros(holes_count, dtype=bool)
    small[1:] = hole_stats[1:, cv2.CC_STAT_AREA] <= config.max_hole_px
    touches_border = np.unique(np.concatenate([holes[0], holes[-1], holes[:, 0], holes[:, -1]]))
    small[touches_border] = False
    return kept | small[holes]


_COLOUR_SAMPLES = 5000
_MIN_COLOUR_FRACTION = 0.001
"""``table`` colour model: fewer pixels of colours off the table than this fraction of the
image are taken for noise, and the height cue finds the fabric."""


def _chroma(lab: np.ndarray) -> np.ndarray:
    """Signed a*, b* of (..., 3) uint8 Lab values, float32."""
    return lab[..., 1:].astype(np.float32) - 128.0


_CHROMA_GRID = np.stack(np.meshgrid(np.arange(256), np.arange(256), indexing="ij"), axis=-1)
_CHROMA_GRID = _CHROMA_GRID.astype(np.float32) - 128.0
"""(256, 256, 2) the chroma of every uint8 (a*, b*) pair, indexed [a*, b*]."""


class GeometricSegmenter:
    """Table-plane and colour segmentation of the fabric; needs no learned weights."""

    def __init__(self, config: GeometricSegmenterConfig | None = None) -> None:
        self.config = config or GeometricSegmenterConfig()
        self._worker = BackgroundThread("table-plane")

    def segment(self, frame: RgbdFrame, arms: Sequence[ArmState] = ()) -> np.ndarray:
        """(H, W) boolean fabric mask; see the module docstring for the steps.

        When colour separates, heights, xy and the robot are measured only on the bounding box
        of the fabric-coloured pixels (with the 2-pixel margin of :func:`clean_mask`): nothing
        outside it can become fabric, so the mask is that of the whole image.
        """
        config = self.config
        # the plane fit and the colour clustering are independent: the fit runs meanwhile on
        # the worker thread
        plane = self._worker.submit(fit_table_plane, frame, config)
        if config.colour_model == "table":
            colour_bins = self._colour_bins(frame.rgb)
            table = plane.result()
            fabric_colour = self._not_table_colour(frame, table, colour_bins)
        else:
            fabric_colour = self._fabric_colour(frame.rgb)
            table = plane.result()  # first: a frame without depth raises whatever its colour
        mask = np.zeros(frame.depth.shape, dtype=bool)
        window = WHOLE_IMAGE if fabric_colour is None else _bounding_window(fabric_colour, 2)
        if window is None:
            return mask
        geometry = scene_geometry(frame, table, window)
        heights = geometry.heights
        known = np.isfinite(heights)
        within = ~known | (
            (heights >= config.min_depth_height_m) & (heights <= config.max_fabric_height_m)
        )
        if fabric_colour is None:
            candidate = known & (heights > config.min_raised_height_m) & within
        else:
            candidate = fabric_colour[window] & within
        robot = robot_mask(geometry, arms, config)
        mask[window] = clean_mask(candidate & ~robot, config) & ~robot
        return mask

    def _fabric_colour(self, rgb: np.ndarray) -> np.ndarray | None:
        """Pixels in the fabric's chroma cluster, or None when colour does not separate."""
        config = self.config
        lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB)
        b = config.border_px
        border = np.concatenate(
            [
                lab[:b].reshape(-1, 3),
                lab[-b:].reshape(-1, 3),
                lab[:, :b].reshape(-1, 3),
                lab[:, -b:].reshape(-1, 3),
            ]
        )
        table = np.median(_chroma(border), axis=0)
        flat = lab.reshape(-1, 3)
        rng = np.random.default_rng(config.seed)
        picked = rng.choice(len(flat), min(len(flat), _COLOUR_SAMPLES), replace=False)
        sample = _chroma(flat[picked])
        distance = np.sum((sample - table) ** 2, axis=1)
        fabric = sample[distance >= np.percentile(distance, 99)].mean(axis=0)
        for _ in range(8):
            is_fabric = _closer_to(sample, fabric, table)
            if not is_fabric.any() or is_fabric.all():
                return None
            fabric = sample[is_fabric].mean(axis=0)
            table = sample[~is_fabric].mean(axis=0)
        if np.linalg.norm(fabric - table) < config.min_chroma_separation:
            return None
        # a lookup over the 256 x 256 possible (a*, b*) bytes instead of arithmetic per pixel,
        # by one flat index 256 a* + b*
        index = lab[..., 1].astype(np.intp)
        index <<= 8
        index |= lab[..., 2]
        return _closer_to(_CHROMA_GRID, fabric, table).reshape(-1)[index]

    def _colour_bins(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W) index of each pixel's bin of Lab lightness and chroma (``table`` model)."""
        config = self.config
        lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB)
        lightness_shift = config.table_lightness_bin.bit_length() - 1
        chroma_bits = 8 - (config.table_chroma_bin.bit_length() - 1)
        index = (lab[..., 0] >> lightness_shift).astype(np.uint32)
        index <<= chroma_bits
        index |= lab[..., 1] >> (8 - chroma_bits)
        index <<= chroma_bits
        index |= lab[..., 2] >> (8 - chroma_bits)
        return index

    def _not_table_colour(
        self, frame: RgbdFrame, table: Plane, colour_bins: np.ndarray
    ) -> np.ndarray | None:
        """Pixels of a colour the table does not show, or None when there are too few."""
        config = self.config
        chroma_bins = 256 // config.table_chroma_bin
        shape = (256 // config.table_lightness_bin, chroma_bins, chroma_bins)
        height, width = colour_bins.shape
        b = min(config.border_px, height // 2, width // 2)
        seen = []
        for strip in (
            (slice(0, b), slice(None)),
            (slice(height - b, height), slice(None)),
            (slice(b, height - b), slice(0, b)),
            (slice(b, height - b), slice(width - b, width)),
        ):
            heights = scene_geometry(frame, table, strip).heights
            on_table = np.abs(np.nan_to_num(heights, nan=np.inf)) <= config.table_level_m
            seen.append(colour_bins[strip][on_table])
        bins, counts = np.unique(np.concatenate(seen), return_counts=True)
        # each bin's count spreads to its 26 neighbours (a 3 x 3 x 3 maximum filter)
        cells = np.stack(np.unravel_index(bins, shape), axis=1)
        grown = np.zeros(shape, dtype=np.int64)
        for offset in np.ndindex(3, 3, 3):
            moved = np.clip(cells + np.array(offset) - 1, 0, np.array(shape) - 1)
            np.maximum.at(grown, tuple(moved.T), counts)
        not_table = (grown.reshape(-1) < config.table_min_count)[colour_bins]
        few = np.count_nonzero(not_table) < _MIN_COLOUR_FRACTION * not_table.size
        return None if few else not_table


def _closer_to(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether each (..., 2) point is nearer to ``a`` than to ``b``."""
    return points @ (2.0 * (a - b)) > a @ a - b @ b


class Sam2UnavailableError(ImportError):
    """The optional ``sam2`` package is not installed."""


class Sam2Segmenter:
    """SAM2 image segmentation prompted by the geometric mask, without the pads and arms.

    The geometric segmenter's mask gives a box prompt and positive points (the interior points
    furthest from its edge); SAM2's mask is then intersected with the complement of the robot
    mask. ``sam2`` is imported here, not at module import, and nothing is downloaded.

    Args:
        checkpoint: path of a SAM2 checkpoint (``.pt``) the user provides.
        model_config: the SAM2 model config name matching the checkpoint (as ``build_sam2``
            takes it, e.g. ``"configs/sam2.1/sam2.1_hiera_t.yaml"``).
        device: torch device string.
        prompt: the segmenter whose mask prompts SAM2 and removes the robot.
        positive_points: number of interior points in the prompt.

    Raises:
        FileNotFoundError: the checkpoint file does not exist.
        Sam2UnavailableError: the ``sam2`` package is not installed.
    """

    def __init__(
        self,
        checkpoint: str | Path,
        model_config: str = "configs/sam2.1/sam2.1_hiera_t.yaml",
        device: str = "cpu",
        prompt: GeometricSegmenter | None = None,
        positive_points: int = 3,
    ) -> None:
        checkpoint = Path(checkpoint)
        if not checkpoint.is_file():
            raise FileNotFoundError(
                f"SAM2 checkpoint {checkpoint} not found; download one from the SAM2 project "
                "yourself and pass its path (rtff never downloads weights)"
            )
        if positive_points < 1:
            raise ValueError(f"positive_points must be >= 1, got {positive_points}")
        try:
            build = importlib.import_module("sam2.build_sam")
            predictor_module = importlib.import_module("sam2.sam2_image_predictor")
        except ImportError as error:
            raise Sam2UnavailableError(
                "Sam2Segmenter needs the optional 'sam2' package (pip install sam2); "
                f"it could not be imported: {error}"
            ) from error
        model = build.build_sam2(model_config, str(checkpoint), device=device)
        self.predictor = predictor_module.SAM2ImagePredictor(model)
        self.prompt = prompt or GeometricSegmenter()
        self.positive_points = positive_points

    def segment(self, frame: RgbdFrame, arms: Sequence[ArmState] = ()) -> np.ndarray:
        """(H, W) boolean fabric mask from SAM2, without the pads and arms."""
        config = self.prompt.config
        prompt_mask = self.prompt.segment(frame, arms)
        if not prompt_mask.any():
            return prompt_mask
        rows, columns = np.nonzero(prompt_mask)
        box = np.array([columns.min(), rows.min(), columns.max(), rows.max()], dtype=np.float32)
        inside = cv2.distanceTransform(prompt_mask.astype(np.uint8), cv2.DIST_L2, 5).reshape(-1)
        best = np.argsort(inside)[::-1][: self.positive_points]
        points = np.column_stack(np.unravel_index(best, prompt_mask.shape))[:, ::-1]
        self.predictor.set_image(frame.rgb)
        masks, _, _ = self.predictor.predict(
            point_coords=points.astype(np.float32),
            point_labels=np.ones(len(points), dtype=np.int32),
            box=box,
            multimask_output=False,
        )
        geometry = scene_geometry(frame, fit_table_plane(frame, config))
        robot = robot_mask(geometry, arms, config)
        return clean_mask(np.asarray(masks[0]).astype(bool) & ~robot, config) & ~robot
