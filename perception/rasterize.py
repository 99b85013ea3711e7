"""The segmented depth ``D^SEG``: a top-down orthographic height image of a centred cloud.

:func:`rasterize_points` turns ``Q^SEG`` (in the centred local frame of
:mod:`perception.pointcloud`) into the single-channel image the mesh predictor reads. The same
function renders the synthetic training images, so simulated and real inputs go through
identical code.

Image geometry (:class:`RasterConfig`): a square window of side ``extent_m`` centred on the
local origin, ``resolution`` pixels a side. Column ``j`` covers x from ``-E/2 + j s`` to
``-E/2 + (j + 1) s`` and row ``i`` covers y from ``E/2 - i s`` down to ``E/2 - (i + 1) s``, with
``s = E / resolution``: the image is the view from above with +x to the right and +y up.

Normalisation: a pixel holds the height ``z`` of the highest point that falls in it, mapped to

    ``D = floor + (1 - floor) * clip(z / max_height_m, 0, 1)``,

and 0 where no point falls (no fabric, or occluded). So a flat panel on the table reads
``floor`` everywhere on its footprint, a fold ``max_height_m`` high or more reads 1, and the
background is 0, distinct from fabric at table height. Gaps between points narrower than about
twice ``fill_radius_m`` are closed (a morphological closing of the footprint, filled with the
neighbourhood maximum), which makes a sparse down-sampled cloud a solid image without growing
its outline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

DATASET_RESOLUTION = 128
"""``D^SIM`` pixels per side of the synthetic dataset (``rtff generate-data``'s default): the mesh
predictor trains at 128 x 128 on a CPU."""


@dataclass(frozen=True)
class RasterConfig:
    """Size, extent and normalisation of the height image.

    Attributes:
        resolution: pixels per side (the method used 512; 128 trains on a CPU).
        extent_m: side of the square window centred on the local origin, metres.
        max_height_m: height that maps to 1; higher points saturate.
        floor: value of an occupied pixel at table height, in (0, 1); empty pixels are 0.
        fill_radius_m: radius of the closing that fills gaps between points, metres; 0 disables.
    """

    resolution: int = 256
    extent_m: float = 0.8
    max_height_m: float = 0.1
    floor: float = 0.2
    fill_radius_m: float = 0.008

    def __post_init__(self) -> None:
        if self.resolution < 8:
            raise ValueError(f"resolution must be >= 8 pixels, got {self.resolution}")
        if self.extent_m <= 0.0:
            raise ValueError(f"extent_m must be > 0, got {self.extent_m}")
        if self.max_height_m <= 0.0:
            raise ValueError(f"max_height_m must be > 0, got {self.max_height_m}")
        if not 0.0 < self.floor < 1.0:
            raise ValueError(f"floor must lie in (0, 1), got {self.floor}")
        if self.fill_radius_m < 0.0:
            raise ValueError(f"fill_radius_m must be >= 0, got {self.fill_radius_m}")

    @property
    def pixel_size_m(self) -> float:
        """Edge of one pixel, metres."""
        return self.extent_m / self.resolution

    @property
    def fill_radius_px(self) -> int:
        """The closing radius in pixels."""
        return math.ceil(self.fill_radius_m / self.pixel_size_m - 1e-9)

    def encode(self, heights: np.ndarray) -> np.ndarray:
        """Normalised pixel values of heights ``z`` (metres) of occupied pixels."""
        scaled = np.clip(np.asarray(heights, dtype=np.float64) / self.max_height_m, 0.0, 1.0)
        return self.floor + (1.0 - self.floor) * scaled

    def decode(self, values: np.ndarray) -> np.ndarray:
        """Heights in metres of occupied pixel values (the inverse of :meth:`encode`)."""
        values = np.asarray(values, dtype=np.float64)
        return (values - self.floor) / (1.0 - self.floor) * self.max_height_m

    def to_pixels(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer ``(row, column)`` of local-frame (M, 2+) points (may fall outside the image)."""
        xy = np.asarray(xy, dtype=np.float64)
        half = self.extent_m / 2.0
        column = np.floor((xy[:, 0] + half) / self.pixel_size_m).astype(np.int64)
        row = np.floor((half - xy[:, 1]) / self.pixel_size_m).astype(np.int64)
        return row, column

    def pixel_centres(self) -> np.ndarray:
        """(R, R, 2) local xy of every pixel centre."""
        half, s = self.extent_m / 2.0, self.pixel_size_m
        coordinate = np.arange(self.resolution) + 0.5
        x = -half + coordinate * s
        y = half - coordinate * s
        xx, yy = np.meshgrid(x, y)
        return np.stack([xx, yy], axis=-1)


def height_map(points: np.ndarray, config: RasterConfig) -> np.ndarray:
    """(R, R) highest z per pixel of local-frame points; NaN where no point falls."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    rows, columns = config.to_pixels(points)
    inside = (rows >= 0) & (rows < config.resolution) & (columns >= 0)
    inside &= columns < config.resolution
    heights = np.full((config.resolution, config.resolution), -np.inf)
    np.maximum.at(heights, (rows[inside], columns[inside]), points[inside, 2])
    heights[np.isneginf(heights)] = np.nan
    return heights


def rasterize_points(points: np.ndarray, config: RasterConfig | None = None) -> np.ndarray:
    """``D^SEG`` of a cloud in the centred local frame: (R, R) float32, normalised as documented.

    Args:
        points: (M, 3) points in the local frame of their
            :class:`~perception.pointcloud.Centralisation`, metres.
        config: image geometry and normalisation.
    """
    config = config or RasterConfig()
    heights = height_map(points, config)
    occupied = np.isfinite(heights)
    radius = config.fill_radius_px
    if radius > 0 and occupied.any():
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
        closed = cv2.morphologyEx(occupied.astype(np.uint8), cv2.MORPH_CLOSE, kernel) > 0
        lowest = np.nanmin(heights) - 1.0
        grown = cv2.dilate(np.where(occupied, heights, lowest).astype(np.float32), kernel)
        heights = np.where(occupied, heights, np.where(closed, grown, np.nan))
        occupied = closed
    image = np.zeros(heights.shape, dtype=np.float32)
    image[occupied] = config.encode(heights[occupied])
    return image


def image_to_points(image: np.ndarray, config: RasterConfig | None = None) -> np.ndarray:
    """(M, 3) local-frame points of the occupied pixels of a height image (``Q`` from ``D``).

    Each occupied pixel gives one point at its centre and decoded height; this is how the method
    turns ``D^SIM`` into ``Q^SIM``.
    """
    config = config or RasterConfig()
    image = np.asarray(image)
    if image.shape != (config.resolution, config.resolution):
        raise ValueError(
            f"image must be {config.resolution}x{config.resolution} for this config, "
            f"got {image.shape}"
        )
    occupied = image > 0.0
    centres = config.pixel_centres()[occupied]
    return np.column_stack([centres, config.decode(image[occupied])])
