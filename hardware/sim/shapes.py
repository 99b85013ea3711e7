"""Simple triangle meshes of what the simulated camera sees: table, fabric, pads and arm links.

Every shape is a :class:`SurfaceMesh` in the world frame Σw (metres) with per-vertex unit normals
(flat faces duplicate their corner vertices so they shade flat) and the :class:`Surface` it is
made of, which decides its colour, texture and ground-truth label in the renderer.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit


class Surface(IntEnum):
    """What a mesh is made of; indexes the renderer's colour table."""

    TABLE = 0
    FABRIC = 1
    PAD = 2
    ROBOT = 3


@dataclass(frozen=True)
class SurfaceMesh:
    """A triangle mesh in Σw.

    Attributes:
        vertices: (V, 3) positions, metres.
        faces: (F, 3) vertex indices.
        normals: (V, 3) unit vertex normals (the renderer shades two-sided).
        surface: what the mesh is made of.
        uv: (V, 2) texture coordinates in metres (the fabric's template coordinates), or None for
            an untextured surface.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    surface: Surface
    uv: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.vertices)
        if np.shape(self.vertices) != (n, 3) or np.shape(self.normals) != (n, 3):
            raise ValueError(
                f"vertices and normals must both be (V, 3), got {np.shape(self.vertices)} "
                f"and {np.shape(self.normals)}"
            )
        if np.ndim(self.faces) != 2 or np.shape(self.faces)[1] != 3:
            raise ValueError(f"faces must be (F, 3), got {np.shape(self.faces)}")
        if len(self.faces) and (self.faces.min() < 0 or self.faces.max() >= n):
            raise ValueError(
                f"face indices must lie in [0, {n}), got [{self.faces.min()}, {self.faces.max()}]"
            )
        if self.uv is not None and np.shape(self.uv) != (n, 2):
            raise ValueError(f"uv must be (V, 2) like the vertices, got {np.shape(self.uv)}")


def _rotation_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def table(size: tuple[float, float], center: tuple[float, float] = (0.0, 0.0)) -> SurfaceMesh:
    """The table top: an axis-aligned rectangle on z = 0 facing up.

    Args:
        size: (x, y) extent, metres.
        center: (x, y) of its centre, metres.
    """
    if size[0] <= 0 or size[1] <= 0:
        raise ValueError(f"table size must be positive, got {size}")
    hx, hy = size[0] / 2.0, size[1] / 2.0
    cx, cy = center
    vertices = np.array(
        [
            [cx - hx, cy - hy, 0.0],
            [cx + hx, cy - hy, 0.0],
            [cx + hx, cy + hy, 0.0],
            [cx - hx, cy + hy, 0.0],
        ]
    )
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    return SurfaceMesh(vertices, faces, normals, Surface.TABLE)


_BOX_FACES = (  # (normal axis, sign) of the six faces
    (0, 1.0),
    (0, -1.0),
    (1, 1.0),
    (1, -1.0),
    (2, 1.0),
    (2, -1.0),
)


def box(
    center: np.ndarray,
    half_extents: tuple[float, float, float],
    yaw: float = 0.0,
    surface: Surface = Surface.ROBOT,
) -> SurfaceMesh:
    """A box with flat-shaded faces, rotated by ``yaw`` about the vertical through its centre."""
    if min(half_extents) <= 0:
        raise ValueError(f"box half extents must be positive, got {half_extents}")
    h = np.asarray(half_extents, dtype=float)
    vertices, normals, faces = [], [], []
    for axis, sign in _BOX_FACES:
        a, b = [i for i in range(3) if i != axis]
        normal = np.zeros(3)
        normal[axis] = sign
        for da, db in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            corner = np.zeros(3)
            corner[axis] = sign * h[axis]
            corner[a], corner[b] = da * h[a], db * h[b]
            vertices.append(corner)
            normals.append(normal)
        k = len(vertices) - 4
        if (
            np.cross(np.eye(3)[a], np.eye(3)[b])[axis] * sign > 0
        ):  # counter-clockwise seen from outside
            faces += [[k, k + 1, k + 2], [k, k + 2, k + 3]]
        else:
            faces += [[k, k + 2, k + 1], [k, k + 3, k + 2]]
    rotation = _rotation_z(yaw)
    return SurfaceMesh(
        np.asarray(vertices) @ rotation.T + np.asarray(center, dtype=float),
        np.asarray(faces, dtype=np.int64),
        np.asarray(normals) @ rotation.T,
        surface,
    )


def cylinder(
    start: np.ndarray,
    end: np.ndarray,
    radius: float,
    surface: Surface = Surface.ROBOT,
    segments: int = 16,
) -> SurfaceMesh:
    """A closed cylinder from ``start`` to ``end`` (smooth side, flat caps)."""
    if radius <= 0 or segments < 3:
        raise ValueError(f"cylinder needs radius > 0 and segments >= 3, got {radius}, {segments}")
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    axis = end - start
    length = float(np.linalg.norm(axis))
    if length <= 0:
        raise ValueError("cylinder start and end must differ")
    axis /= length
    ax, ay, az = axis.tolist()
    # e1 = axis × helper for the helper x (or y where the axis is nearly along x), e2 = axis × e1
    e1 = np.array([0.0, az, -ay]) if abs(ax) < 0.9 else np.array([-az, 0.0, ax])
    e1 /= np.linalg.norm(e1)
    bx, by, bz = e1.tolist()
    e2 = np.array([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])
    cos, sin, faces = _cylinder_topology(segments)
    ring = cos[:, None] * e1 + sin[:, None] * e2  # (S, 3) unit radial
    s = segments
    # the side's ring at start (0..S-1) and at end (S..2S-1) with radial normals, then each cap:
    # its centre and ring with axial normals
    vertices = np.empty((4 * s + 2, 3))
    normals = np.empty((4 * s + 2, 3))
    vertices[:s] = start + radius * ring
    vertices[s : 2 * s] = end + radius * ring
    normals[: 2 * s] = np.concatenate([ring, ring])
    for first, centre, sign in ((2 * s, start, -1.0), (3 * s + 1, end, 1.0)):
        vertices[first] = centre
        vertices[first + 1 : first + 1 + s] = centre + radius * ring
        normals[first : first + 1 + s] = sign * axis
    return SurfaceMesh(vertices, faces, normals, surface)


@functools.cache
def _cylinder_topology(segments: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cosines and sines of a ring of ``segments`` and the faces of :func:`cylinder` (read-only)."""
    angles = 2.0 * np.pi * np.arange(segments) / segments
    i = np.arange(segments)
    j = (i + 1) % segments
    faces = [np.stack([i, j, segments + j], 1), np.stack([i, segments + j, segments + i], 1)]
    offset = 2 * segments
    for sign in (-1.0, 1.0):
        first, second = (i, j) if sign > 0 else (j, i)  # counter-clockwise seen from outside
        faces.append(
            np.stack([np.full(segments, offset), offset + 1 + first, offset + 1 + second], 1)
        )
        offset += segments + 1
    result = (np.cos(angles), np.sin(angles), np.concatenate(faces).astype(np.int64))
    for array in result:
        array.setflags(write=False)
    return result


@njit(cache=True, nogil=True)
def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals of a triangle mesh (counter-clockwise faces point out)."""
    normals = np.zeros_like(vertices)
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        e1 = vertices[b] - vertices[a]
        e2 = vertices[c] - vertices[a]
        n0 = e1[1] * e2[2] - e1[2] * e2[1]
        n1 = e1[2] * e2[0] - e1[0] * e2[2]
        n2 = e1[0] * e2[1] - e1[1] * e2[0]
        for k in (a, b, c):
            normals[k, 0] += n0
            normals[k, 1] += n1
            normals[k, 2] += n2
    for k in range(normals.shape[0]):
        length = np.sqrt(normals[k, 0] ** 2 + normals[k, 1] ** 2 + normals[k, 2] ** 2)
        if length > 0.0:
            normals[k] /= length
        else:
            normals[k, 2] = 1.0
    return normals


def fabric(vertices: np.ndarray, faces: np.ndarray, template_uv: np.ndarray) -> SurfaceMesh:
    """The fabric mesh at its current vertex positions, textured by its template coordinates.

    Args:
        vertices: (N, 3) current positions in Σw.
        faces: (F, 3) the template's faces.
        template_uv: (N, 2) the template's flat (x, y) coordinates, metres.
    """
    vertices = np.ascontiguousarray(vertices, dtype=float)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    return SurfaceMesh(
        vertices, faces, vertex_normals(vertices, faces), Surface.FABRIC, template_uv
    )


@dataclass(frozen=True)
class ArmLinkGeometry:
    """Occluding shapes of one arm above its pad: a vertical wrist and a forearm to the arm base.

    Attributes:
        wrist_radius: radius of the vertical wrist cylinder on top of the pad, metres.
        wrist_length: height of the wrist above the pad's top, metres.
        forearm_radius: radius of the forearm cylinder from the wrist's top to the arm base, metres.
    """

    wrist_radius: float = 0.02
    wrist_length: float = 0.12
    forearm_radius: float = 0.035

    def __post_init__(self) -> None:
        for name in ("wrist_radius", "wrist_length", "forearm_radius"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


def pad(
    bottom_center: np.ndarray, yaw: float, size: tuple[float, float] | float, thickness: float
) -> SurfaceMesh:
    """A pressing pad whose contact face is centred at ``bottom_center``.

    Args:
        bottom_center: (3,) centre of the pad's contact face in Σw.
        yaw: rotation about z, radians.
        size: (x, y) side lengths of a rectangular pad, or the radius of a round one, metres.
        thickness: pad height, metres.
    """
    bottom_center = np.asarray(bottom_center, dtype=float)
    top = bottom_center + [0.0, 0.0, thickness]
    if np.ndim(size) == 0:
        return cylinder(bottom_center, top, float(size), Surface.PAD, segments=24)
    return box(
        bottom_center + [0.0, 0.0, thickness / 2.0],
        (size[0] / 2.0, size[1] / 2.0, thickness / 2.0),
        yaw,
        Surface.PAD,
    )


def arm_links(
    pad_top: np.ndarray, base: np.ndarray, geometry: ArmLinkGeometry
) -> tuple[SurfaceMesh, SurfaceMesh]:
    """The wrist (vertical, on top of the pad) and the forearm (wrist top to arm base).

    Args:
        pad_top: (3,) centre of the pad's top face in Σw.
        base: (3,) position of the arm base (shoulder) in Σw.
        geometry: link dimensions.
    """
    pad_top = np.asarray(pad_top, dtype=float)
    wrist_top = pad_top + [0.0, 0.0, geometry.wrist_length]
    wrist = cylinder(pad_top, wrist_top, geometry.wrist_radius)
    forearm = cylinder(wrist_top, np.asarray(base, dtype=float), geometry.forearm_radius)
    return wrist, forearm
