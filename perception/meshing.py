"""Near-uniform triangle meshing of a simple polygon.

The mesher is the force-based relaxation of Persson and Strang ("A simple mesh generator in
MATLAB", SIAM Review 2004): points start on a hexagonal lattice inside the polygon, edges act as
repulsive springs towards a common rest length, points pushed outside are projected back onto the
boundary, and the Delaunay triangulation is refreshed as points move. Fixed points (outline
corners, keypoints) never move, so they are exact mesh vertices. The vertex count is exactly the
one requested, which the rest of rtff relies on (every mesh of a fabric shares the template's
vertex order and count).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import Delaunay

_DELTA_T = 0.2
_FORCE_SCALE = 1.2
_MOVE_TOLERANCE = 1e-3
_RETRIANGULATE_TOLERANCE = 0.1


class MeshingError(ValueError):
    """The polygon could not be meshed as requested."""


@dataclass(frozen=True)
class PlanarMesh:
    """A triangulation of a polygon.

    Attributes:
        vertices: (N, 2) vertex positions.
        faces: (F, 3) vertex indices, counter-clockwise.
    """

    vertices: np.ndarray
    faces: np.ndarray


def doubled_signed_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) twice the signed area of each planar triangle (positive when counter-clockwise)."""
    a = vertices[faces[:, 1], :2] - vertices[faces[:, 0], :2]
    b = vertices[faces[:, 2], :2] - vertices[faces[:, 0], :2]
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def triangle_angles_deg(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) interior angles in degrees of each triangle, at its three corners."""
    corners = vertices[faces]
    angles = np.empty(faces.shape, dtype=float)
    for k in range(3):
        a = corners[:, (k + 1) % 3] - corners[:, k]
        b = corners[:, (k + 2) % 3] - corners[:, k]
        cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        angles[:, k] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return angles


def mesh_polygon(
    polygon: np.ndarray,
    n_vertices: int,
    fixed_points: np.ndarray | None = None,
    max_iterations: int = 600,
) -> PlanarMesh:
    """Mesh a simple polygon with exactly ``n_vertices`` near-uniform vertices.

    Args:
        polygon: (M, 2) counter-clockwise outline, not closed.
        n_vertices: number of mesh vertices, fixed points included.
        fixed_points: (K, 2) points that must be vertices (inside or on the outline).
        max_iterations: cap on relaxation iterations.

    Returns:
        The mesh; faces are counter-clockwise.

    Raises:
        MeshingError: too few vertices for the fixed points, or the relaxation did not give a
            single connected mesh that covers the polygon.
    """
    shape = shapely.Polygon(polygon)
    ring = shape.exterior
    fixed = np.zeros((0, 2)) if fixed_points is None else np.asarray(fixed_points, dtype=float)
    if n_vertices < max(len(fixed) + 3, 8):
        raise MeshingError(
            f"{n_vertices} vertices is too few: need at least {max(len(fixed) + 3, 8)} "
            f"({len(fixed)} fixed points)"
        )

    def signed_distance(points: np.ndarray) -> np.ndarray:
        distance = shapely.distance(ring, shapely.points(points))
        inside = shapely.contains_xy(shape, points[:, 0], points[:, 1])
        return np.where(inside, -distance, distance)

    spacing, free = _interior_lattice(shape, n_vertices - len(fixed), fixed, signed_distance)
    points = np.vstack([fixed, free])
    is_fixed = np.arange(len(points)) < len(fixed)

    last_triangulated = np.full_like(points, np.inf)
    bars = np.zeros((0, 2), dtype=int)
    for _ in range(max_iterations):
        if (
            np.max(np.linalg.norm(points - last_triangulated, axis=1))
            > _RETRIANGULATE_TOLERANCE * spacing
        ):
            last_triangulated = points.copy()
            faces = _inside_faces(points, signed_distance, spacing)
            bars = _unique_edges(faces)
        vectors = points[bars[:, 0]] - points[bars[:, 1]]
        lengths = np.linalg.norm(vectors, axis=1)
        rest = _FORCE_SCALE * np.sqrt(np.mean(lengths**2))
        push = np.maximum(rest - lengths, 0.0) / lengths
        force = vectors * push[:, None]
        total = np.zeros_like(points)
        np.add.at(total, bars[:, 0], force)
        np.add.at(total, bars[:, 1], -force)
        total[is_fixed] = 0.0
        step = _DELTA_T * total
        points = points + step
        outside = signed_distance(points) > 0.0
        outside &= ~is_fixed
        if np.any(outside):
            points[outside] = _project_onto(ring, points[outside])
        interior = signed_distance(points) < -1e-3 * spacing
        if (
            not np.any(interior)
            or np.max(np.linalg.norm(step[interior], axis=1)) < _MOVE_TOLERANCE * spacing
        ):
            break

    faces = _inside_faces(points, signed_distance, spacing)
    faces = _drop_boundary_slivers(points, faces, signed_distance, spacing)
    used = np.unique(faces)
    if len(used) != len(points):
        raise MeshingError(
            f"{len(points) - len(used)} vertices ended up outside every triangle; "
            "request more vertices or simplify the outline"
        )
    faces = _counter_clockwise(points, faces)
    boundary_loop(faces)  # raises unless the mesh is one disk
    return PlanarMesh(points, faces)


def _interior_lattice(shape, count: int, fixed: np.ndarray, signed_distance):
    """Exactly ``count`` hexagonal-lattice points inside ``shape``, and the lattice spacing.

    The spacing is the largest (found by bisection) whose lattice, kept off the boundary and the
    fixed points, still has ``count`` points; the surplus nearest the boundary is dropped.
    """

    def lattice(spacing: float) -> np.ndarray:
        points = _hex_lattice(shape, spacing)
        points = points[signed_distance(points) < -0.3 * spacing]
        if len(fixed) and len(points):
            near_fixed = np.min(np.linalg.norm(points[:, None] - fixed[None], axis=2), axis=1)
            points = points[near_fixed > 0.5 * spacing]
        return points

    # A hex lattice holds 2 / (sqrt(3) h^2) points per unit area.
    high = float(np.sqrt(2.0 * shape.area / (np.sqrt(3.0) * max(count, 1))))
    low = high / 4.0
    for _ in range(40):
        middle = 0.5 * (low + high)
        if len(lattice(middle)) >= count:
            low = middle
        else:
            high = middle
    points = lattice(low)
    if len(points) < count:
        raise MeshingError(f"cannot place {count} interior points; the outline is too thin")
    order = np.argsort(signed_distance(points), kind="stable")
    return low, points[order[len(points) - count :]]


def _hex_lattice(shape: shapely.Polygon, spacing: float) -> np.ndarray:
    xmin, ymin, xmax, ymax = shape.bounds
    ys = np.arange(ymin, ymax + spacing, spacing * np.sqrt(3.0) / 2.0)
    xs = np.arange(xmin, xmax + spacing, spacing)
    x, y = np.meshgrid(xs, ys)
    x = x + (np.arange(len(ys)) % 2)[:, None] * spacing / 2.0
    return np.column_stack([x.ravel(), y.ravel()])


def _inside_faces(points: np.ndarray, signed_distance, spacing: float) -> np.ndarray:
    faces = Delaunay(points).simplices
    centroids = points[faces].mean(axis=1)
    return faces[signed_distance(centroids) < -1e-3 * spacing]


def _drop_boundary_slivers(points, faces, signed_distance, spacing) -> np.ndarray:
    """Remove flat triangles whose three corners all lie on the outline."""
    on_boundary = signed_distance(points) > -1e-6 * spacing
    doubled_area = np.abs(doubled_signed_areas(points, faces))
    sliver = on_boundary[faces].all(axis=1) & (doubled_area < 0.25 * spacing**2)
    return faces[~sliver]


def _unique_edges(faces: np.ndarray) -> np.ndarray:
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(edges, axis=1), axis=0)


def _project_onto(ring: shapely.LinearRing, points: np.ndarray) -> np.ndarray:
    along = shapely.line_locate_point(ring, shapely.points(points))
    return shapely.get_coordinates(shapely.line_interpolate_point(ring, along))


def _counter_clockwise(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    signed = doubled_signed_areas(points, faces)
    faces = faces.copy()
    faces[signed < 0] = faces[signed < 0][:, [0, 2, 1]]
    return faces


def boundary_loop(faces: np.ndarray) -> np.ndarray:
    """Vertex indices of the mesh boundary, in order along the single boundary loop.

    Raises:
        MeshingError: the boundary is not one closed loop (the mesh has holes or pieces).
    """
    directed = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    boundary = directed[counts[inverse.reshape(-1)] == 1]
    successor = dict(zip(boundary[:, 0].tolist(), boundary[:, 1].tolist(), strict=True))
    if len(successor) != len(boundary):
        raise MeshingError("mesh boundary is not manifold (a vertex is pinched)")
    start = int(boundary[0, 0])
    loop = [start]
    while (nxt := successor[loop[-1]]) != start:
        loop.append(nxt)
        if len(loop) > len(boundary):
            raise MeshingError("mesh boundary does not close")
    if len(loop) != len(boundary):
        raise MeshingError(
            f"mesh boundary has several loops ({len(boundary) - len(loop)} edges off the outer "
            "loop): the mesh has holes or disconnected pieces"
        )
    return np.asarray(loop)
