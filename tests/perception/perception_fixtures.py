"""A tiny analytic RGB-D renderer for perception tests: a table, a height-field fabric and pads.

Rays of a top-down pinhole camera are intersected with the table plane z = 0, a fabric given
as a polygon footprint with a height function, and round pads (flat discs at their top height).
Fabric is found by a fixed-point iteration on the height field, which converges for the gentle
wrinkles used here. The label image follows the simulator's convention (0 table, 1 fabric,
2 robot).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely import contains_xy

from hardware.interfaces import CameraIntrinsics, RgbdFrame

TABLE_RGB = np.array([196.0, 190.0, 178.0])
FABRIC_RGB = np.array([52.0, 96.0, 168.0])
PAD_RGB = np.array([38.0, 38.0, 42.0])


def top_down_camera(height_m: float = 1.0) -> np.ndarray:
    """Camera-to-world transform of a camera ``height_m`` above the origin looking down.

    Image columns go along +x and rows along -y.
    """
    transform = np.eye(4)
    transform[:3, :3] = np.diag([1.0, -1.0, -1.0])
    transform[2, 3] = height_m
    return transform


def small_intrinsics(width: int = 320, height: int = 240) -> CameraIntrinsics:
    """Intrinsics with the simulator's field of view (70 x 55 degrees) at a test-size resolution."""
    return CameraIntrinsics.from_fov(width, height, 70.0, 55.0)


@dataclass(frozen=True)
class Pad:
    """A round pad seen from above: its top disc."""

    x: float
    y: float
    radius: float = 0.035
    top: float = 0.03


def rectangle(cx: float, cy: float, sx: float, sy: float, yaw: float = 0.0) -> np.ndarray:
    """(4, 2) corners of a rectangle of sides ``sx``, ``sy`` centred at (cx, cy), rotated by yaw."""
    corners = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy]]) / 2.0
    c, s = np.cos(yaw), np.sin(yaw)
    return corners @ np.array([[c, s], [-s, c]]) + [cx, cy]


def render(
    footprint: np.ndarray,
    height: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    pads: Sequence[Pad] = (),
    intrinsics: CameraIntrinsics | None = None,
    camera_to_world: np.ndarray | None = None,
    noise_m: float = 0.0,
    seed: int = 0,
) -> tuple[RgbdFrame, np.ndarray]:
    """Render the scene; returns the frame and its (H, W) label image."""
    intrinsics = intrinsics or small_intrinsics()
    camera_to_world = top_down_camera() if camera_to_world is None else camera_to_world
    height = height or (lambda x, y: np.zeros_like(x))
    polygon = shapely.Polygon(footprint)
    u, v = np.meshgrid(np.arange(intrinsics.width), np.arange(intrinsics.height))
    rays = np.stack(
        [
            (u - intrinsics.cx) / intrinsics.fx,
            (v - intrinsics.cy) / intrinsics.fy,
            np.ones(u.shape),
        ],
        axis=-1,
    )
    rotation, origin = camera_to_world[:3, :3], camera_to_world[:3, 3]
    directions = rays @ rotation.T

    def at_height(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = (z - origin[2]) / directions[..., 2]
        return origin[0] + t * directions[..., 0], origin[1] + t * directions[..., 1]

    z = np.zeros(u.shape)
    for _ in range(30):
        x, y = at_height(z)
        z = np.where(contains_xy(polygon, x, y), np.maximum(height(x, y), 0.0), 0.0)
    x, y = at_height(z)
    on_fabric = contains_xy(polygon, x, y)
    z = np.where(on_fabric, z, 0.0)
    labels = np.where(on_fabric, 1, 0).astype(np.uint8)
    eps = 1e-4
    gx = (height(x + eps, y) - height(x - eps, y)) / (2 * eps)
    gy = (height(x, y + eps) - height(x, y - eps)) / (2 * eps)
    lambert = 0.4 + 0.6 / np.sqrt(1.0 + gx**2 + gy**2)
    rgb = np.where(on_fabric[..., None], FABRIC_RGB * lambert[..., None], TABLE_RGB)
    for pad in pads:
        px, py = at_height(np.full(u.shape, pad.top))
        hit = np.hypot(px - pad.x, py - pad.y) <= pad.radius
        hit &= pad.top >= z
        z = np.where(hit, pad.top, z)
        labels[hit] = 2
        rgb[hit] = PAD_RGB
    t = (z - origin[2]) / directions[..., 2]
    depth = (t * rays[..., 2]).astype(np.float32)
    if noise_m > 0.0:
        depth += np.random.default_rng(seed).normal(0.0, noise_m, depth.shape).astype(np.float32)
    frame = RgbdFrame(
        rgb=np.clip(rgb, 0, 255).astype(np.uint8),
        depth=depth,
        intrinsics=intrinsics,
        camera_to_world=camera_to_world,
    )
    return frame, labels


def bump(cx: float, cy: float, amplitude: float, width: float):
    """A Gaussian bump height function (a wrinkle-like raised patch)."""

    def height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return amplitude * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2.0 * width**2))

    return height
