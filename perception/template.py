"""The template mesh: one canonical flat mesh of the panel that every fabric state shares.

The template ``T = (V^TPL, E^TPL)`` is meshed from the panel's CAD outline. The predicted mesh,
the simulator's mesh and the target mesh all reuse its vertex order and connectivity, so the
per-vertex alignment error needs no registration (section III-B of the method).

Template frame: the outline's area centroid is the origin, axes as in the CAD drawing (the shipped
T-shirt panel has its neckline towards +y and its hem towards -y), all vertices on z = 0, metres.
"Left" and "right" keypoints are on the -x and +x sides of the drawing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from perception.meshing import PlanarMesh, boundary_loop, mesh_polygon, triangle_angles_deg
from perception.outline import Outline, OutlineError, read_outline

DEFAULT_VERTEX_COUNT = 562
DEFAULT_PANEL = "tshirt_front_panel.dxf"
MIN_VERTEX_COUNT = 20
_KEYPOINT_SNAP_FRACTION = (
    0.5  # of the mesh spacing: a named keypoint this near the outline lies on it
)


@dataclass(frozen=True)
class TemplateMesh:
    """A flat, triangulated fabric panel in the template frame.

    Attributes:
        vertices: (N, 3) positions in metres, z = 0.
        faces: (F, 3) counter-clockwise vertex indices.
        edges: (E, 2) unique undirected edges ``i < j``.
        rest_lengths: (E,) edge lengths of the flat panel, metres.
        boundary: (B,) boundary vertex indices, counter-clockwise along the outline.
        keypoints: semantic keypoint name -> vertex index.
        outline: (M, 2) the outline polygon in the template frame, metres.
        name: a label for messages and plots (the source file's stem).
    """

    vertices: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    rest_lengths: np.ndarray
    boundary: np.ndarray
    keypoints: dict[str, int] = field(default_factory=dict)
    outline: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    name: str = "template"

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return len(self.vertices)

    @property
    def face_areas(self) -> np.ndarray:
        """(F,) area of each triangle, m²."""
        corners = self.vertices[self.faces]
        cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        return 0.5 * np.linalg.norm(cross, axis=1)

    @property
    def area(self) -> float:
        """Surface area of the mesh in m²."""
        return float(self.face_areas.sum())

    @property
    def outline_area(self) -> float:
        """Area of the outline polygon in m² (shoelace formula)."""
        x, y = self.outline[:, 0], self.outline[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    @property
    def min_angle_deg(self) -> float:
        """Smallest interior angle of any triangle, degrees."""
        return float(triangle_angles_deg(self.vertices[:, :2], self.faces).min())

    @property
    def mean_edge_length(self) -> float:
        """Mean rest length of the edges, metres."""
        return float(self.rest_lengths.mean())

    @property
    def keypoint_indices(self) -> np.ndarray:
        """Vertex indices of the keypoints, in the order of :attr:`keypoints`."""
        return np.fromiter(self.keypoints.values(), dtype=int, count=len(self.keypoints))

    @property
    def is_boundary(self) -> np.ndarray:
        """(N,) boolean mask of boundary vertices."""
        mask = np.zeros(self.n_vertices, dtype=bool)
        mask[self.boundary] = True
        return mask

    @property
    def vertex_areas(self) -> np.ndarray:
        """(N,) lumped area per vertex (a third of each adjacent triangle), m²."""
        areas = np.zeros(self.n_vertices)
        np.add.at(areas, self.faces.reshape(-1), np.repeat(self.face_areas / 3.0, 3))
        return areas

    @classmethod
    def from_outline(
        cls,
        outline: Outline,
        n_vertices: int = DEFAULT_VERTEX_COUNT,
        scale: float = 1.0,
        name: str | None = None,
    ) -> TemplateMesh:
        """Mesh an outline into a template.

        Args:
            outline: the panel outline in metres, in CAD coordinates.
            n_vertices: exact number of vertices of the mesh.
            scale: uniform scale about the area centroid (the method tests 0.8).
            name: label; defaults to the outline's source file stem.

        Raises:
            OutlineError: bad scale, too few vertices, a keypoint outside the panel, or an outline
                that cannot be meshed; the message names the source.
        """
        if not np.isfinite(scale) or scale <= 0.0:
            raise OutlineError(outline.source, f"scale must be a positive number, got {scale}")
        if n_vertices < MIN_VERTEX_COUNT:
            raise OutlineError(
                outline.source,
                f"{n_vertices} vertices requested; a template needs >= {MIN_VERTEX_COUNT}",
            )
        centred = outline.transformed(scale, -outline.centroid)
        spacing = np.sqrt(2.0 * centred.area / (np.sqrt(3.0) * n_vertices))
        names, fixed = _fixed_points(centred, spacing)
        try:
            planar = _meshed(centred.points, n_vertices, fixed)
        except ValueError as error:
            raise OutlineError(outline.source, f"cannot mesh outline: {error}") from error
        vertices = np.column_stack([planar.vertices, np.zeros(len(planar.vertices))])
        edges = np.unique(
            np.sort(
                np.vstack(
                    [planar.faces[:, [0, 1]], planar.faces[:, [1, 2]], planar.faces[:, [2, 0]]]
                ),
                axis=1,
            ),
            axis=0,
        )
        rest = np.linalg.norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], axis=1)
        return cls(
            vertices=vertices,
            faces=planar.faces,
            edges=edges,
            rest_lengths=rest,
            boundary=boundary_loop(planar.faces),
            keypoints={n: i for i, n in enumerate(names)},  # fixed points come first
            outline=centred.points,
            name=name or outline.name or Path(outline.source).stem,
        )

    @classmethod
    def load(
        cls,
        path: str | Path,
        n_vertices: int = DEFAULT_VERTEX_COUNT,
        scale: float = 1.0,
        units: str | None = None,
        keypoints_path: str | Path | None = None,
        layer: str | None = None,
        piece: str | None = None,
        size: str | None = None,
        unfold: bool = True,
    ) -> TemplateMesh:
        """Read an outline file (see :func:`perception.outline.read_outline`) and mesh it."""
        outline = read_outline(
            path,
            units=units,
            layer=layer,
            keypoints_path=keypoints_path,
            piece=piece,
            size=size,
            unfold=unfold,
        )
        return cls.from_outline(outline, n_vertices=n_vertices, scale=scale)

    def scaled(self, factor: float) -> TemplateMesh:
        """The same mesh with every length multiplied by ``factor`` (same vertex order)."""
        if not np.isfinite(factor) or factor <= 0.0:
            raise ValueError(f"scale factor must be positive, got {factor}")
        return TemplateMesh(
            self.vertices * factor,
            self.faces,
            self.edges,
            self.rest_lengths * factor,
            self.boundary,
            dict(self.keypoints),
            self.outline * factor,
            self.name,
        )


_MESH_CACHE: dict[tuple, PlanarMesh] = {}
_MESH_CACHE_SIZE = 16


def _meshed(polygon: np.ndarray, n_vertices: int, fixed: np.ndarray) -> PlanarMesh:
    """:func:`~perception.meshing.mesh_polygon`, remembered for the process; returns copies.

    Meshing is pure and is the slow part of loading a template, which every episode does.
    """
    polygon, fixed = np.ascontiguousarray(polygon), np.ascontiguousarray(fixed)
    key = (polygon.shape, polygon.tobytes(), n_vertices, fixed.shape, fixed.tobytes())
    if key not in _MESH_CACHE:
        if len(_MESH_CACHE) >= _MESH_CACHE_SIZE:
            _MESH_CACHE.pop(next(iter(_MESH_CACHE)))
        _MESH_CACHE[key] = mesh_polygon(polygon, n_vertices, fixed)
    mesh = _MESH_CACHE[key]
    return PlanarMesh(mesh.vertices.copy(), mesh.faces.copy())


def clear_mesh_cache() -> None:
    """Forget the meshes remembered by :meth:`TemplateMesh.from_outline` (for tests)."""
    _MESH_CACHE.clear()


def default_panel_path() -> Path:
    """Path of the shipped T-shirt front panel outline (400 mm x 550 mm)."""
    return Path(str(resources.files("perception") / "data" / DEFAULT_PANEL))


def default_template(n_vertices: int = DEFAULT_VERTEX_COUNT, scale: float = 1.0) -> TemplateMesh:
    """The shipped T-shirt front panel as a template mesh."""
    return TemplateMesh.load(default_panel_path(), n_vertices=n_vertices, scale=scale)


def _fixed_points(outline: Outline, spacing: float) -> tuple[list[str], np.ndarray]:
    """Names and positions of the vertices the mesh must contain: keypoints, then outline corners.

    Named keypoints close to the outline are snapped onto it. Without named keypoints, the outline
    corners are the keypoints (``corner_0``, ``corner_1``, ... counter-clockwise).
    """
    polygon = outline.polygon
    ring = polygon.exterior
    names: list[str] = []
    points: list[np.ndarray] = []
    for name, xy in outline.keypoints.items():
        point = _snap_to_outline(ring, polygon, xy, spacing, outline.source, name)
        names.append(name)
        points.append(point)
    corners = outline.points[outline.corners()]
    for k, corner in enumerate(corners):
        if points and np.min(np.linalg.norm(np.asarray(points) - corner, axis=1)) < 0.5 * spacing:
            continue
        if not outline.keypoints:
            names.append(f"corner_{k}")
        points.append(corner)
    # Unnamed corners stay fixed vertices; only the named ones are keypoints.
    return names, np.asarray(points).reshape(-1, 2)


def _snap_to_outline(ring, polygon, xy, spacing, source, name) -> np.ndarray:
    import shapely

    point = shapely.Point(xy)
    distance = ring.distance(point)
    if distance <= _KEYPOINT_SNAP_FRACTION * spacing:
        snapped = ring.interpolate(ring.project(point))
        return np.array([snapped.x, snapped.y])
    if not polygon.contains(point):
        raise OutlineError(
            source, f"keypoint {name!r} at {np.round(xy, 4).tolist()} m lies outside the outline"
        )
    return np.asarray(xy, dtype=float)
