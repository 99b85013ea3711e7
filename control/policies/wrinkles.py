"""Reading wrinkles off an estimated mesh, using the template's rest geometry.

Everything here is a function of what the coarse policy observes — the estimated mesh ``V̂`` in
the template's vertex order — plus the template itself, never of simulator state. The template
makes two things easy that a point cloud makes hard: raised regions are connected components
over the template's edges, and the fabric "missing" across a ridge is the difference between a
pair of vertices' rest distance and their current planar distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from perception.template import TemplateMesh


@dataclass(frozen=True)
class Wrinkle:
    """One raised region of the panel.

    Attributes:
        vertices: indices of the raised vertices.
        peak_height: largest height above the table, m.
        centre: (2,) height-weighted xy centre, m.
        normal: (2,) unit direction across the ridge (along which fabric is compressed).
        direction: (2,) unit direction along the ridge.
        half_width: half the extent of the region across the ridge, m.
        volume: Σ height × vertex area, m³ (how much fabric stands up).
        rest_centre: (2,) centre of the region on the flat template, a location that does not
            move with the panel (used to recognise the same wrinkle again).
    """

    vertices: np.ndarray
    peak_height: float
    centre: np.ndarray
    normal: np.ndarray
    direction: np.ndarray
    half_width: float
    volume: float
    rest_centre: np.ndarray


class PanelGeometry:
    """Rest-geometry look-ups of one template, computed once.

    Args:
        template: the panel template.
    """

    def __init__(self, template: TemplateMesh) -> None:
        self.template = template
        n = template.n_vertices
        i, j = template.edges[:, 0], template.edges[:, 1]
        self._adjacency = coo_matrix(
            (np.ones(2 * len(i)), (np.r_[i, j], np.r_[j, i])), shape=(n, n)
        ).tocsr()
        weights = np.r_[template.rest_lengths, template.rest_lengths]
        graph = coo_matrix((weights, (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
        self.boundary_distance = dijkstra(graph, indices=template.boundary, min_only=True)
        """(N,) geodesic rest distance of every vertex to the panel boundary, m."""
        self.vertex_areas = template.vertex_areas
        rest = template.vertices[:, :2]
        self.rest_distances = np.linalg.norm(rest[:, None, :] - rest[None, :, :], axis=2)
        """(N, N) straight-line distances between the vertices on the flat template, m."""

    def components(self, mask: np.ndarray) -> list[np.ndarray]:
        """Connected components (over template edges) of the vertices where ``mask`` is set."""
        index = np.flatnonzero(mask)
        if len(index) == 0:
            return []
        sub = self._adjacency[index][:, index]
        count, labels = connected_components(sub, directed=False)
        return [index[labels == k] for k in range(count)]

    def rest_distance(self, a: int, b: int) -> float:
        """Straight-line distance between two vertices on the flat template, m."""
        return float(self.rest_distances[a, b])


def compression_direction(
    geometry: PanelGeometry, vertices: np.ndarray, region: np.ndarray
) -> tuple[np.ndarray, float]:
    """Direction (current frame, unit xy) in which the region's fabric is most compressed.

    Fits the planar deformation gradient ``F`` (rest xy to current xy) of the edges touching
    ``region`` by least squares; the smallest singular direction of ``F`` is where the projected
    fabric is shortest, i.e. across the wrinkle.

    Returns:
        The unit direction and the stretch ratio along it (below 1 where fabric is missing).
    """
    edges = geometry.template.edges
    touching = np.isin(edges, region).any(axis=1)
    rest = geometry.template.vertices[:, :2]
    d_rest = rest[edges[touching, 1]] - rest[edges[touching, 0]]
    d_now = vertices[edges[touching, 1], :2] - vertices[edges[touching, 0], :2]
    gradient = np.linalg.lstsq(d_rest, d_now, rcond=None)[0].T  # d_now ≈ F d_rest
    u, singular, _ = np.linalg.svd(gradient)
    return u[:, 1] / np.linalg.norm(u[:, 1]), float(singular[1])


def find_wrinkles(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    height_tolerance: float = 0.005,
    min_vertices: int = 2,
) -> list[Wrinkle]:
    """Raised regions of the estimated mesh, most voluminous first.

    Args:
        geometry: rest-geometry look-ups of the template.
        vertices: (N, 3) estimated mesh in Σw.
        height_tolerance: height above the table that counts as raised, m (the flatness
            tolerance).
        min_vertices: smaller regions are ignored (estimation noise).
    """
    vertices = np.asarray(vertices, dtype=float)
    heights = vertices[:, 2]
    wrinkles = []
    for region in geometry.components(heights > height_tolerance):
        if len(region) < min_vertices:
            continue
        weights = heights[region]
        centre = np.average(vertices[region, :2], axis=0, weights=weights)
        normal, _ = compression_direction(geometry, vertices, region)
        direction = np.array([-normal[1], normal[0]])
        across = (vertices[region, :2] - centre) @ normal
        rest_centre = np.average(geometry.template.vertices[region, :2], axis=0, weights=weights)
        wrinkles.append(
            Wrinkle(
                vertices=region,
                peak_height=float(weights.max()),
                centre=centre,
                normal=normal,
                direction=direction,
                half_width=float(np.max(np.abs(across))),
                volume=float(np.sum(weights * geometry.vertex_areas[region])),
                rest_centre=rest_centre,
            )
        )
    return sorted(wrinkles, key=lambda w: -w.volume)


def flat_vertices(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    height_tolerance: float,
    edge_margin: float,
) -> np.ndarray:
    """Mask of vertices that lie flat on the table at least ``edge_margin`` inside the boundary."""
    flat = np.asarray(vertices)[:, 2] <= height_tolerance
    return flat & (geometry.boundary_distance >= edge_margin)


def excess_length(geometry: PanelGeometry, vertices: np.ndarray, a: int, b: int) -> float:
    """Fabric missing between vertices ``a`` and ``b``: rest distance minus current planar distance.

    Positive when the fabric between them is bunched up (a wrinkle), negative when stretched.
    """
    now = float(np.linalg.norm(np.asarray(vertices)[a, :2] - np.asarray(vertices)[b, :2]))
    return geometry.rest_distance(a, b) - now


def body_pose(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    height_tolerance: float,
    outlier_distance: float = 0.02,
    rounds: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """Planar rigid pose of the panel's flat body: where the rest template lies now.

    Fits ``x ≈ R r + t`` (planar Kabsch) from the template's rest positions ``r`` to the
    current positions ``x`` of the flat vertices, then refits without those farther than
    ``outlier_distance`` from the fit (flat pieces that are displaced: a folded-over flap lying
    on the table, the far side of a ridge), ``rounds`` times.

    Returns:
        The (2, 2) rotation ``R`` and (2,) translation ``t``; ``R r + t`` is where each vertex
        would be if the panel lay flat with its body where it is.
    """
    vertices = np.asarray(vertices, dtype=float)
    rest, now = geometry.template.vertices[:, :2], vertices[:, :2]
    use = vertices[:, 2] <= height_tolerance
    if use.sum() < 3:
        use = np.ones(len(vertices), dtype=bool)
    for _ in range(rounds):
        rotation, translation = _kabsch_2d(rest[use], now[use])
        residual = np.linalg.norm(rest @ rotation.T + translation - now, axis=1)
        inliers = use & (residual <= outlier_distance)
        if inliers.sum() < 3 or np.array_equal(inliers, use):
            break
        use = inliers
    return rotation, translation


def _kabsch_2d(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares planar rotation and translation taking ``source`` onto ``target``."""
    a, b = source - source.mean(axis=0), target - target.mean(axis=0)
    angle = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s], [s, c]])
    return rotation, target.mean(axis=0) - source.mean(axis=0) @ rotation.T
