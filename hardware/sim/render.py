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
template coordinates so that the texture moves with the cloth. A :class:`TableTexture` (a printed
calibration board) is a picture lying on the table top: where the table is seen, its albedo
replaces the table's. The camera's pose is fixed, so what the texture looks like through each
pixel (averaged over a grid of sub-pixel rays, as a sensor integrates its pixel) is computed
once, when the renderer is made; a frame then only copies it onto the pixels that show the table.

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
        paper_rgb: albedo of white paper on the table (a printed board), 0-255.
        ink_rgb: albedo of black ink on that paper, 0-255.
        light_direction: (3,) direction towards the light in Σw (normalised here).
        ambient: ambient fraction of the light in [0, 1].
        weave_period: period of the fabric's weave pattern in template coordinates, metres.
        weave_contrast: depth of the weave modulation in [0, 1).
    """

    table_rgb: tuple[int, int, int] = (196, 190, 178)
    fabric_rgb: tuple[int, int, int] = (52, 96, 168)
    pad_rgb: tuple[int, int, int] = (38, 38, 42)
    robot_rgb: tuple[int, int, int] = (150, 152, 158)
    paper_rgb: tuple[int, int, int] = (235, 235, 232)
    ink_rgb: tuple[int, int, int] = (22, 22, 24)
    light_direction: tuple[float, float, float] = (0.3, -0.2, 1.0)
    ambient: float = 0.35
    weave_period: float = 0.012
    weave_contrast: float = 0.3

    def __post_init__(self) -> None:
        for name in ("table_rgb", "fabric_rgb", "pad_rgb", "robot_rgb", "paper_rgb", "ink_rgb"):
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
class TableTexture:
    """A picture lying on the table top (z = 0), e.g. a printed calibration board.

    Attributes:
        albedo: (H, W, 3) uint8 albedo of the picture's pixels.
        world_to_texture: (2, 3) affine map from Σw ``(x, y, 1)`` on the table to continuous
            texture coordinates ``(column, row)``; texture pixel ``(r, c)`` covers
            ``[c, c + 1) x [r, r + 1)``.
    """

    albedo: np.ndarray
    world_to_texture: np.ndarray

    def __post_init__(self) -> None:
        albedo = np.ascontiguousarray(self.albedo)
        if albedo.ndim != 3 or albedo.shape[2] != 3 or albedo.dtype != np.uint8 or not albedo.size:
            raise ValueError(
                f"albedo must be a non-empty (H, W, 3) uint8 image, got {albedo.shape}"
            )
        transform = np.asarray(self.world_to_texture, dtype=float)
        if transform.shape != (2, 3) or not np.isfinite(transform).all():
            raise ValueError(f"world_to_texture must be a finite (2, 3) map, got {transform.shape}")
        if abs(np.linalg.det(transform[:, :2])) < 1e-12:
            raise ValueError("world_to_texture must be invertible")
        object.__setattr__(self, "albedo", albedo)
        object.__setattr__(self, "world_to_texture", transform)

    def corners_world(self) -> np.ndarray:
        """(4, 3) the picture's corners on the table in Σw."""
        height, width = self.albedo.shape[:2]
        texture = np.array([[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]])
        linear, shift = self.world_to_texture[:, :2], self.world_to_texture[:, 2]
        xy = np.linalg.solve(linear, (texture - shift).T).T
        return np.column_stack([xy, np.zeros(4)])


_TEXTURE_SUBSAMPLES = 4  # sub-pixel rays per axis averaged into a textured pixel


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
        table_texture: a picture lying on the table top, shown wherever the table is seen
            (None: the plain table).
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        camera_to_world: np.ndarray,
        shading: Shading | None = None,
        near: float = 0.05,
        table_texture: TableTexture | None = None,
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
        self._texture = None if table_texture is None else self._textured_view(table_texture)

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
        if self._texture is not None:
            shown, colours = self._texture
            on_table = shown & (result.labels == LABEL_TABLE)
            result.rgb[on_table] = colours[on_table]
        return result

    def _textured_view(self, texture: TableTexture) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) pixels whose rays meet the picture, and (H, W, 3) their shaded colours.

        Each pixel averages the albedo under a grid of sub-pixel rays (those that miss the
        picture see the table), lit as the table top is lit.
        """
        k = self.intrinsics
        shape = (k.height, k.width)
        shown = np.zeros(shape, dtype=bool)
        colours = np.zeros((*shape, 3), dtype=np.uint8)
        rows, columns = self._texture_window(texture)
        if rows.start >= rows.stop or columns.start >= columns.stop:
            return shown, colours
        n = _TEXTURE_SUBSAMPLES
        offsets = (np.arange(n) + 0.5) / n - 0.5
        v, u = np.mgrid[rows, columns].astype(float)
        u = u[..., None, None] + offsets[None, None, None, :]
        v = v[..., None, None] + offsets[None, None, :, None]
        rotation, origin = self.camera_to_world[:3, :3], self.camera_to_world[:3, 3]
        rays = np.stack(np.broadcast_arrays((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0), -1)
        rays = rays @ rotation.T
        with np.errstate(divide="ignore", invalid="ignore"):
            along = -origin[2] / rays[..., 2]
        hits = (along > 0) & np.isfinite(along)
        xy = origin[:2] + np.where(hits, along, 0.0)[..., None] * rays[..., :2]
        t = texture.world_to_texture
        column = np.floor(xy @ t[0, :2] + t[0, 2]).astype(np.int64)
        row = np.floor(xy @ t[1, :2] + t[1, 2]).astype(np.int64)
        height, width = texture.albedo.shape[:2]
        inside = hits & (column >= 0) & (column < width) & (row >= 0) & (row < height)
        albedo = np.where(
            inside[..., None],
            texture.albedo[np.clip(row, 0, height - 1), np.clip(column, 0, width - 1)],
            self._colours[Surface.TABLE],
        )
        mean = albedo.reshape(*albedo.shape[:2], n * n, 3).mean(axis=2)
        ambient = self.shading.ambient
        shade = ambient + (1.0 - ambient) * min(abs(self._light[2]), 1.0)  # the table faces +z
        shown[rows, columns] = inside.any(axis=(2, 3))
        colours[rows, columns] = np.minimum(255.0, mean * shade + 0.5).astype(np.uint8)
        return shown, colours

    def _texture_window(self, texture: TableTexture) -> tuple[slice, slice]:
        """Rows and columns of the image that can see the picture (all when it is behind)."""
        k = self.intrinsics
        corners = texture.corners_world()
        camera = (corners - self.camera_to_world[:3, 3]) @ self.camera_to_world[:3, :3]
        if (camera[:, 2] <= self.near).any():
            return slice(0, k.height), slice(0, k.width)
        u = k.fx * camera[:, 0] / camera[:, 2] + k.cx
        v = k.fy * camera[:, 1] / camera[:, 2] + k.cy
        return (
            slice(max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 2, k.height)),
            slice(max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 2, k.width)),
        )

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
