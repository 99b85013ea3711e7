"""Alignment geometry between meshes of one template: errors, flatness, pose error, IoU.

All functions take (N, 3) vertex arrays in the world frame that share the template's vertex
order, are vectorised numpy, and return plain floats or arrays.

Pose-error convention: :func:`planar_pose_error` returns the pose of the *current* mesh relative
to the *target*, about the target's centroid: ``current ≈ R(θ) (target - c*) + c* + p``. So
``p`` equals the xy part of the mean alignment error ``ē`` and both vanish at the target; the
transform that brings the current mesh onto the target is its inverse (the method's
``(p_t, θ_t)`` up to that sign).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import cKDTree

from perception.meshing import boundary_loop, doubled_signed_areas
from perception.template import TemplateMesh

DEFAULT_FLATNESS_TOLERANCE_M = 0.005


def alignment_errors(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per-vertex alignment errors ``E_t = {e_i = v̂_i - v*_i}`` (eq. 1), shape (N, 3)."""
    current, target = _same_shape(current, target)
    return current - target


def mean_alignment_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Mean alignment error ``ē_t = mean_i(v̂_i - v*_i)`` (eq. 1), shape (3,)."""
    return alignment_errors(current, target).mean(axis=0)


def mean_alignment_error_norm(current: np.ndarray, target: np.ndarray) -> float:
    """``‖ē_t‖_2`` in metres: the quantity the RTFF task minimises (eq. 2)."""
    return float(np.linalg.norm(mean_alignment_error(current, target)))


def flatness(
    vertices: np.ndarray, tolerance_m: float = DEFAULT_FLATNESS_TOLERANCE_M, table_z: float = 0.0
) -> float:
    """Flatness ``Φ``: the fraction of vertices within ``tolerance_m`` of the table height."""
    if tolerance_m < 0:
        raise ValueError(f"flatness tolerance must be >= 0 m, got {tolerance_m}")
    heights = np.asarray(vertices, dtype=float)[:, 2] - table_z
    return float(np.mean(np.abs(heights) <= tolerance_m))


@dataclass(frozen=True)
class PlanarPoseError:
    """Planar pose of the current mesh relative to the target ``ē^p = (p, θ)``.

    Attributes:
        x: translation along x of the centroid, metres.
        y: translation along y of the centroid, metres.
        theta: rotation about z around the target's centroid, radians in (-π, π].
    """

    x: float
    y: float
    theta: float

    @property
    def translation_norm(self) -> float:
        """‖p‖ in metres."""
        return float(np.hypot(self.x, self.y))

    def as_vector(self) -> np.ndarray:
        """The vector ``(x, y, θ)``."""
        return np.array([self.x, self.y, self.theta])


def planar_pose_error(current: np.ndarray, target: np.ndarray) -> PlanarPoseError:
    """Least-squares planar rigid pose of ``current`` relative to ``target`` (planar Kabsch).

    Minimises ``Σ_i ‖R(θ) (v*_i - c*) + c* + p - v̂_i‖²`` over the xy coordinates.
    """
    current, target = _same_shape(current, target)
    c_cur, c_tgt = current[:, :2].mean(axis=0), target[:, :2].mean(axis=0)
    a, b = target[:, :2] - c_tgt, current[:, :2] - c_cur
    sin = np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    cos = np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])
    dx, dy = c_cur - c_tgt
    return PlanarPoseError(float(dx), float(dy), float(np.arctan2(sin, cos)))


def rigid_pose_error(current: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares 3D rigid pose of ``current`` relative to ``target`` (Kabsch).

    Returns:
        ``(R, t)`` with ``current ≈ R (target - c*) + c* + t``: R is a proper (3, 3) rotation,
        t the (3,) centroid translation.
    """
    current, target = _same_shape(current, target)
    c_cur, c_tgt = current.mean(axis=0), target.mean(axis=0)
    covariance = (current - c_cur).T @ (target - c_tgt)
    u, _, vt = np.linalg.svd(covariance)
    sign = np.sign(np.linalg.det(u @ vt)) or 1.0
    rotation = u @ np.diag([1.0, 1.0, sign]) @ vt
    return rotation, c_cur - c_tgt


def projected_iou(current: np.ndarray, target: np.ndarray, faces: np.ndarray) -> float:
    """IoU of the two meshes' footprints on the table (eq. 10).

    Each footprint is the exact union of the mesh's triangles projected onto the xy plane; areas
    are exact polygon areas, not a raster.
    """
    current, target = _same_shape(current, target)
    footprint_a, footprint_b = footprint(current, faces), footprint(target, faces)
    union = shapely.area(shapely.union(footprint_a, footprint_b))
    if union == 0.0:
        return 0.0
    return float(shapely.area(shapely.intersection(footprint_a, footprint_b)) / union)


def footprint(vertices: np.ndarray, faces: np.ndarray) -> shapely.Geometry:
    """Union of the mesh's triangles projected onto the table plane.

    Where every projected triangle keeps its counter-clockwise orientation and the projected
    boundary is a simple polygon, the projection is one-to-one and the footprint is exactly that
    polygon; otherwise (folds, overlaps) the triangles are unioned.
    """
    xy = np.asarray(vertices, dtype=float)[:, :2]
    doubled_area = doubled_signed_areas(xy, faces)
    if np.all(doubled_area > 0.0):
        outline = shapely.Polygon(xy[boundary_loop(faces)])
        if outline.is_valid:
            return outline
    triangles = xy[faces[np.abs(doubled_area) > 1e-14]]
    return shapely.union_all(shapely.polygons(triangles))


def mean_vertex_error(predicted: np.ndarray, truth: np.ndarray) -> float:
    """MVE: mean Euclidean distance between corresponding vertices, metres."""
    predicted, truth = _same_shape(predicted, truth)
    return float(np.linalg.norm(predicted - truth, axis=1).mean())


def mean_keypoint_error(predicted: np.ndarray, truth: np.ndarray, template: TemplateMesh) -> float:
    """MKE: mean Euclidean distance over the template's semantic keypoints, metres."""
    if not template.keypoints:
        raise ValueError(f"template {template.name!r} has no keypoints")
    index = template.keypoint_indices
    predicted, truth = _same_shape(predicted, truth)
    return mean_vertex_error(predicted[index], truth[index])


def one_sided_chamfer(points: np.ndarray, vertices: np.ndarray) -> float:
    """Mean distance from each point to its nearest mesh vertex (eq. 5 and 7), metres."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0:
        raise ValueError("one-sided Chamfer distance needs at least one point")
    distances, _ = cKDTree(np.asarray(vertices, dtype=float)).query(points)
    return float(distances.mean())


def target_mesh(template: TemplateMesh, x: float, y: float, yaw: float) -> np.ndarray:
    """The flat target ``M*``: the template turned by ``yaw`` about its origin, moved to (x, y).

    Args:
        template: the panel template (origin at its area centroid).
        x: target x of the template origin in Σw, metres.
        y: target y of the template origin in Σw, metres.
        yaw: target rotation about z, radians.

    Returns:
        (N, 3) target vertex positions on the table (z = 0).
    """
    return place_mesh(template.vertices, x, y, yaw)


def place_mesh(vertices: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """Rotate (N, 3) vertices by ``yaw`` about the z axis through the origin, then add (x, y)."""
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(vertices, dtype=float) @ rotation.T + np.array([x, y, 0.0])


def _same_shape(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"meshes must both be (N, 3) with the same N, got {a.shape} and {b.shape}")
    return a, b
