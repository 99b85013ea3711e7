"""A deterministic numba z-buffer rasteriser for the simulated RGB-D camera.

:class:`Renderer` draws a list of :class:`~hardware.sim.shapes.SurfaceMesh` es through a pinhole
camera and returns the clean depth image (metres along the optical axis, 0 where nothing is hit),
a shaded RGB image and a ground-truth label image (:data:`LABEL_TABLE`, :data:`LABEL_FABRIC`,
:data:`LABEL_ROBOT`, :data:`LABEL_NONE`).

The rasteriser scans every triangle row by row over the exact span its edge functions allow and
shades a pixel whenever the triangle is nearer there than anything drawn before (largest ``1/z``;
ties keep the earlier triangle, so the result is deterministic, and drawing near surfaces first
saves work). Meshes that never move (the table) can be passed as ``static``: they are drawn
once into a cached layer that fills in wherever it is nearer than the moving meshes, which gives
the same image as drawing them last, without redrawing most of the image every frame. Depth,
intensity and texture coordinates are interpolated perspective-correctly.
Shading is per vertex (two-sided Lambert with ambient under one directional light, Gouraud
interpolation) times the surface colour, modulated on the fabric by a weave pattern of its
template coordinates so that the texture moves with the cloth.

Pixel centres sit at integer pixel coordinates, matching
:class:`~hardware.interfaces.CameraIntrinsics` (``u = fx x / z + cx``). Triangles are clipped
against the near plane in the camera frame, so a surface that extends behind the camera (a large
table seen by a tilted camera) still renders.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from hardware.interfaces import CameraIntrinsics
from hardware.sim.shapes import Surface, SurfaceMesh

LABEL_TABLE = 0
LABEL_FABRIC = 1
LABEL_ROBOT = 2
LABEL_NONE = 255
SURFACE_LABELS = {
    Surface.TABLE: LABEL_TABLE,
    Surface.FABRIC: LABEL_FABRIC,
    Surface.PAD: LABEL_ROBOT,
    Surface.ROBOT: LABEL_ROBOT,
}

_BARYCENTRIC_TOLERANCE = 1e-9  # pixels this close outside a shared edge belong to both triangles


def _rgb(value: tuple[int, int, int], name: str) -> tuple[int, int, int]:
    if len(value) != 3 or not all(0 <= int(c) <= 255 for c in value):
        raise ValueError(f"{name} must be three integers in [0, 255], got {value}")
    return tuple(int(c) for c in value)


@dataclass(frozen=True)
class Shading:
    """Colours and lighting of the rendered RGB image.

    Attributes:
        table_rgb: albedo of the table top, 0-255.
        fabric_rgb: albedo of the fabric, 0-255.
        pad_rgb: albedo of the pressing pads, 0-255.
        robot_rgb: albedo of the arm links, 0-255.
        light_direction: (3,) direction towards the light in Σw (normalised here).
        ambient: ambient fraction of the light in [0, 1].
        weave_period: period of the fabric's weave pattern in template coordinates, metres.
        weave_contrast: depth of the weave modulation in [0, 1).
    """

    table_rgb: tuple[int, int, int] = (196, 190, 178)
    fabric_rgb: tuple[int, int, int] = (52, 96, 168)
    pad_rgb: tuple[int, int, int] = (38, 38, 42)
    robot_rgb: tuple[int, int, int] = (150, 152, 158)
    light_direction: tuple[float, float, float] = (0.3, -0.2, 1.0)
    ambient: float = 0.35
    weave_period: float = 0.012
    weave_contrast: float = 0.3

    def __post_init__(self) -> None:
        for name in ("table_rgb", "fabric_rgb", "pad_rgb", "robot_rgb"):
            object.__setattr__(self, name, _rgb(getattr(self, name), name))
        light = np.asarray(self.light_direction, dtype=float)
        if light.shape != (3,) or not np.isfinite(light).all() or np.linalg.norm(light) == 0:
            raise ValueError(
                f"light_direction must be a finite non-zero 3-vector, got {self.light_direction}"
            )
        if not 0.0 <= self.ambient <= 1.0:
            raise ValueError(f"ambient must lie in [0, 1], got {self.ambient}")
        if self.weave_period <= 0:
            raise ValueError(f"weave_period must be positive, got {self.weave_period}")
        if not 0.0 <= self.weave_contrast < 1.0:
            raise ValueError(f"weave_contrast must lie in [0, 1), got {self.weave_contrast}")

    def colour_table(self) -> np.ndarray:
        """(4, 3) float albedos indexed by :class:`~hardware.sim.shapes.Surface`."""
        colours = {
            Surface.TABLE: self.table_rgb,
            Surface.FABRIC: self.fabric_rgb,
            Surface.PAD: self.pad_rgb,
            Surface.ROBOT: self.robot_rgb,
        }
        return np.array([colours[s] for s in Surface], dtype=float)


@dataclass(frozen=True)
class RenderResult:
    """One clean render.

    Attributes:
        depth: (H, W) float32 depth along the optical axis in metres, 0 where nothing is hit.
        rgb: (H, W, 3) uint8 shaded colour, black where nothing is hit.
        labels: (H, W) uint8 ground-truth labels (``LABEL_*``).
    """

    depth: np.ndarray
    rgb: np.ndarray
    labels: np.ndarray


# columns of a clipped triangle's vertex rows: camera-frame position, intensity, texture (u, v)
_X, _Y, _Z, _S, _U, _V = range(6)


@njit(cache=True, nogil=True, error_model="numpy")
def _rasterize(
    vertices: np.ndarray,
    faces: np.ndarray,
    intensity: np.ndarray,
    uv: np.ndarray,
    face_colour: np.ndarray,
    face_textured: np.ndarray,
    face_label: np.ndarray,
    world_to_camera: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    near: float,
    weave_frequency: float,
    weave_contrast: float,
    inv_depth: np.ndarray,
    depth: np.ndarray,
    rgb: np.ndarray,
    labels: np.ndarray,
) -> None:
    n = vertices.shape[0]
    attributes = np.empty((n, 6))
    r = world_to_camera
    for i in range(n):
        x, y, z = vertices[i, 0], vertices[i, 1], vertices[i, 2]
        attributes[i, _X] = r[0, 0] * x + r[0, 1] * y + r[0, 2] * z + r[0, 3]
        attributes[i, _Y] = r[1, 0] * x + r[1, 1] * y + r[1, 2] * z + r[1, 3]
        attributes[i, _Z] = r[2, 0] * x + r[2, 1] * y + r[2, 2] * z + r[2, 3]
        attributes[i, _S] = intensity[i]
        attributes[i, _U] = uv[i, 0] * weave_frequency
        attributes[i, _V] = uv[i, 1] * weave_frequency
    triangle = np.empty((3, 6))
    polygon = np.empty((4, 6))
    for f in range(faces.shape[0]):
        for k in range(3):
            triangle[k] = attributes[faces[f, k]]
        colour = face_colour[f]
        textured, label = face_textured[f], face_label[f]
        in_front = 0
        for k in range(3):
            if triangle[k, _Z] >= near:
                in_front += 1
        if in_front == 3:
            _draw(
                triangle,
                colour,
                textured,
                label,
                fx,
                fy,
                cx,
                cy,
                weave_contrast,
                inv_depth,
                depth,
                rgb,
                labels,
            )
            continue
        if in_front == 0:
            continue
        # Sutherland-Hodgman against z = near: one triangle (one vertex in front) or a quad (two)
        m = 0
        for k in range(3):
            a, b = triangle[k], triangle[(k + 1) % 3]
            if a[_Z] >= near:
                polygon[m] = a
                m += 1
            if (a[_Z] >= near) != (b[_Z] >= near):
                t = (near - a[_Z]) / (b[_Z] - a[_Z])
                polygon[m] = a + t * (b - a)
                polygon[m, _Z] = near
                m += 1
        for k in range(1, m - 1):
            triangle[0] = polygon[0]
            triangle[1] = polygon[k]
            triangle[2] = polygon[k + 1]
            _draw(
                triangle,
                colour,
                textured,
                label,
                fx,
                fy,
                cx,
                cy,
                weave_contrast,
                inv_depth,
                depth,
                rgb,
                labels,
            )


@njit(cache=True, error_model="numpy", inline="always")
def _draw(
    triangle: np.ndarray,
    colour: np.ndarray,
    textured: bool,
    label: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    weave_contrast: float,
    inv_depth: np.ndarray,
    depth: np.ndarray,
    rgb: np.ndarray,
    labels: np.ndarray,
) -> None:
    """Z-test and shade one triangle in front of the near plane (rows of ``_X.._V``)."""
    height, width = inv_depth.shape
    iz0, iz1, iz2 = 1.0 / triangle[0, _Z], 1.0 / triangle[1, _Z], 1.0 / triangle[2, _Z]
    x0, y0 = fx * triangle[0, _X] * iz0 + cx, fy * triangle[0, _Y] * iz0 + cy
    x1, y1 = fx * triangle[1, _X] * iz1 + cx, fy * triangle[1, _Y] * iz1 + cy
    x2, y2 = fx * triangle[2, _X] * iz2 + cx, fy * triangle[2, _Y] * iz2 + cy
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    if abs(area) < 1e-12:
        return
    xmin = max(0.0, np.ceil(min(x0, x1, x2)))
    xmax = min(width - 1.0, np.floor(max(x0, x1, x2)))
    ymin = max(0.0, np.ceil(min(y0, y1, y2)))
    ymax = min(height - 1.0, np.floor(max(y0, y1, y2)))
    if xmin > xmax or ymin > ymax:
        return
    # screen-space barycentric of vertex k: l_k(x, y) = ax_k x + ay_k y + c_k
    inv = 1.0 / area
    ax0, ay0 = -(y2 - y1) * inv, (x2 - x1) * inv
    ax1, ay1 = -(y0 - y2) * inv, (x0 - x2) * inv
    ax2, ay2 = -(y1 - y0) * inv, (x1 - x0) * inv
    c0 = -(ax0 * x1 + ay0 * y1)
    c1 = -(ax1 * x2 + ay1 * y2)
    c2 = -(ax2 * x0 + ay2 * y0)
    # 1/z and every attribute divided by z are affine in screen space
    wx = ax0 * iz0 + ax1 * iz1 + ax2 * iz2
    wy = ay0 * iz0 + ay1 * iz1 + ay2 * iz2
    w0 = c0 * iz0 + c1 * iz1 + c2 * iz2
    s0, s1, s2 = triangle[0, _S] * iz0, triangle[1, _S] * iz1, triangle[2, _S] * iz2
    sx, sy, sc = (
        ax0 * s0 + ax1 * s1 + ax2 * s2,
        ay0 * s0 + ay1 * s1 + ay2 * s2,
        c0 * s0 + c1 * s1 + c2 * s2,
    )
    u0, u1, u2 = triangle[0, _U] * iz0, triangle[1, _U] * iz1, triangle[2, _U] * iz2
    ux, uy, uc = (
        ax0 * u0 + ax1 * u1 + ax2 * u2,
        ay0 * u0 + ay1 * u1 + ay2 * u2,
        c0 * u0 + c1 * u1 + c2 * u2,
    )
    v0, v1, v2 = triangle[0, _V] * iz0, triangle[1, _V] * iz1, triangle[2, _V] * iz2
    vx, vy, vc = (
        ax0 * v0 + ax1 * v1 + ax2 * v2,
        ay0 * v0 + ay1 * v1 + ay2 * v2,
        c0 * v0 + c1 * v1 + c2 * v2,
    )
    red, green, blue = colour[0], colour[1], colour[2]
    tol = _BARYCENTRIC_TOLERANCE
    for yi in range(int(ymin), int(ymax) + 1):
        k0 = ay0 * yi + c0
        k1 = ay1 * yi + c1
        k2 = ay2 * yi + c2
        lo, hi = xmin, xmax
        if ax0 > 0.0:
            lo = max(lo, np.ceil((-tol - k0) / ax0))
        elif ax0 < 0.0:
            hi = min(hi, np.floor((-tol - k0) / ax0))
        elif k0 < -tol:
            continue
        if ax1 > 0.0:
            lo = max(lo, np.ceil((-tol - k1) / ax1))
        elif ax1 < 0.0:
            hi = min(hi, np.floor((-tol - k1) / ax1))
        elif k1 < -tol:
            continue
        if ax2 > 0.0:
            lo = max(lo, np.ceil((-tol - k2) / ax2))
        elif ax2 < 0.0:
            hi = min(hi, np.floor((-tol - k2) / ax2))
        elif k2 < -tol:
            continue
        if lo > hi:
            continue
        row_w = wy * yi + w0
        row_s = sy * yi + sc
        row_u = uy * yi + uc
        row_v = vy * yi + vc
        for xi in range(int(lo), int(hi) + 1):
            w = wx * xi + row_w
            if w <= inv_depth[yi, xi]:
                continue
            inv_depth[yi, xi] = w
            z = 1.0 / w
            depth[yi, xi] = z
            shade = (sx * xi + row_s) * z
            if textured:
                u = (ux * xi + row_u) * z
                v = (vx * xi + row_v) * z
                # product of two triangle waves in [-1, 1]: a soft basket-weave checker
                tu = 4.0 * abs(u - np.floor(u) - 0.5) - 1.0
                tv = 4.0 * abs(v - np.floor(v) - 0.5) - 1.0
                shade *= 1.0 - weave_contrast * (0.5 + 0.5 * tu * tv)
            rgb[yi, xi, 0] = np.uint8(min(255.0, red * shade + 0.5))
            rgb[yi, xi, 1] = np.uint8(min(255.0, green * shade + 0.5))
            rgb[yi, xi, 2] = np.uint8(min(255.0, blue * shade + 0.5))
            labels[yi, xi] = label


class Renderer:
    """Renders surface meshes through a pinhole camera.

    Args:
        intrinsics: the camera's intrinsics (image size and focal lengths).
        camera_to_world: (4, 4) pose of the camera frame (x right, y down, z along the optical
            axis) in Σw.
        shading: colours and lighting.
        near: near plane, metres; triangles with a vertex closer than this are dropped.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        camera_to_world: np.ndarray,
        shading: Shading | None = None,
        near: float = 0.05,
    ) -> None:
        if near <= 0:
            raise ValueError(f"near plane must be positive, got {near}")
        self.intrinsics = intrinsics
        self.camera_to_world = np.asarray(camera_to_world, dtype=float)
        self.world_to_camera = np.linalg.inv(self.camera_to_world)
        self.shading = shading or Shading()
        self.near = float(near)
        self._inv_depth = np.zeros((intrinsics.height, intrinsics.width))
        self._static: tuple[tuple[SurfaceMesh, ...], np.ndarray, RenderResult] | None = None
        self._colours = self.shading.colour_table()
        self._textured = np.array([s == Surface.FABRIC for s in Surface])
        self._labels = np.array([SURFACE_LABELS[s] for s in Surface], dtype=np.uint8)
        light = np.asarray(self.shading.light_direction, dtype=float)
        self._light = light / np.linalg.norm(light)

    def render(
        self, meshes: Sequence[SurfaceMesh], static: Sequence[SurfaceMesh] = ()
    ) -> RenderResult:
        """Render the meshes; where two surfaces are exactly as near, the earlier mesh wins.

        Args:
            meshes: the meshes to draw, nearest to the camera first where possible (cheaper).
            static: meshes drawn after ``meshes`` that never move (the same objects every call):
                rendered once and kept, then laid in wherever they are nearer.
        """
        self._inv_depth.fill(0.0)
        result = self._draw(meshes, self._inv_depth)
        if static:
            static = tuple(static)
            if self._static is None or not _same_meshes(self._static[0], static):
                inv_depth = np.zeros_like(self._inv_depth)
                self._static = (static, inv_depth, self._draw(static, inv_depth))
            _, inv_depth, layer = self._static
            _lay_in(
                inv_depth,
                layer.depth,
                layer.rgb,
                layer.labels,
                self._inv_depth,
                result.depth,
                result.rgb,
                result.labels,
            )
        return result

    def _draw(self, meshes: Sequence[SurfaceMesh], inv_depth: np.ndarray) -> RenderResult:
        """Draw ``meshes`` into fresh images and ``inv_depth`` (zero where nothing was drawn)."""
        vertices, faces, normals, uv, face_surface = _pack(meshes)
        ambient = self.shading.ambient
        intensity = ambient + (1.0 - ambient) * np.minimum(np.abs(normals @ self._light), 1.0)
        k = self.intrinsics
        shape = (k.height, k.width)
        depth = np.zeros(shape, dtype=np.float32)
        rgb = np.zeros((*shape, 3), dtype=np.uint8)
        labels = np.full(shape, LABEL_NONE, dtype=np.uint8)
        _rasterize(
            vertices,
            faces,
            intensity,
            uv,
            self._colours[face_surface],
            self._textured[face_surface],
            self._labels[face_surface],
            self.world_to_camera,
            k.fx,
            k.fy,
            k.cx,
            k.cy,
            self.near,
            1.0 / self.shading.weave_period,
            self.shading.weave_contrast,
            inv_depth,
            depth,
            rgb,
            labels,
        )
        return RenderResult(depth, rgb, labels)


def _same_meshes(first: tuple[SurfaceMesh, ...], second: tuple[SurfaceMesh, ...]) -> bool:
    return len(first) == len(second) and all(a is b for a, b in zip(first, second, strict=True))


@njit(cache=True, nogil=True)
def _lay_in(layer_inv, layer_depth, layer_rgb, layer_labels, inv_depth, depth, rgb, labels):
    """Copy the layer's pixels that are strictly nearer than what was drawn (as if drawn after)."""
    height, width = inv_depth.shape
    for yi in range(height):
        for xi in range(width):
            if layer_inv[yi, xi] > inv_depth[yi, xi]:
                inv_depth[yi, xi] = layer_inv[yi, xi]
                depth[yi, xi] = layer_depth[yi, xi]
                rgb[yi, xi, 0] = layer_rgb[yi, xi, 0]
                rgb[yi, xi, 1] = layer_rgb[yi, xi, 1]
                rgb[yi, xi, 2] = layer_rgb[yi, xi, 2]
                labels[yi, xi] = layer_labels[yi, xi]


def _pack(meshes: Sequence[SurfaceMesh]):
    if not meshes:
        empty = np.zeros((0, 3))
        return empty, np.zeros((0, 3), np.int64), empty, np.zeros((0, 2)), np.zeros(0, np.int64)
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    vertices = np.concatenate([m.vertices for m in meshes]).astype(float, copy=False)
    normals = np.concatenate([m.normals for m in meshes]).astype(float, copy=False)
    faces = np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]).astype(
        np.int64
    )
    uv = np.concatenate(
        [m.uv if m.uv is not None else np.zeros((len(m.vertices), 2)) for m in meshes]
    )
    face_surface = np.concatenate([np.full(len(m.faces), int(m.surface), np.int64) for m in meshes])
    return vertices, faces, normals, uv.astype(float, copy=False), face_surface
