"""The residual correction ``δM̂``: a few Adam steps on a one-sided Chamfer loss (eq. 7 to 9).

Starting from the GAT's mesh ``M̂^GAT``, :class:`MeshRefiner` minimises

    ``L_R = λ_Cham-R L_Cham-R + λ_Edge-R L_Edge-R``

over a per-vertex offset ``ΔM`` (initially zero), where ``L_Cham-R`` is the mean distance from
each point of ``Q^SEG`` to its nearest mesh vertex (eq. 7) and ``L_Edge-R`` the mean absolute
change of the template's edge lengths (eq. 8). The method's defaults: five steps, learning rate
2e-3, ``λ_Cham-R = 1`` and ``λ_Edge-R = 0.01``.

Each step finds every point's nearest vertex (a :class:`~perception.neighbours.GridIndex` by
default; scipy's ``cKDTree`` or a brute-force ``cdist`` on request; all exact), then takes the
gradient of ``L_R`` in closed form with those neighbours held fixed (the gradient of the min in
eq. 7 almost everywhere) and applies Adam's update (torch's ``Adam`` defaults: β = (0.9, 0.999),
ε = 1e-8). Everything is numpy in float64: at these sizes (a 562-vertex mesh, 2,000 points)
autograd's bookkeeping cost more than the arithmetic, and the closed form is tested against
torch's autograd and ``Adam``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from perception.neighbours import GridIndex
from perception.template import TemplateMesh

NEIGHBOUR_SEARCHES = ("grid", "kdtree", "cdist")


@dataclass(frozen=True)
class RefineConfig:
    """Settings of the refinement.

    Attributes:
        steps: Adam steps per observation (0 disables the refinement).
        learning_rate: Adam learning rate, metres per step at most about.
        chamfer_weight: ``λ_Cham-R``.
        edge_weight: ``λ_Edge-R``.
        neighbour_search: how the nearest vertices are found, all exact: ``"grid"``
            (:class:`~perception.neighbours.GridIndex`), ``"kdtree"`` (scipy's k-d tree) or
            ``"cdist"`` (brute force).
        max_points: a larger cloud is thinned to at most this many points by a fixed stride
            before the steps (the cost of a step is the nearest-vertex search of every point;
            the mean in eq. 7 needs far fewer points than a voxelised frame gives). None uses
            every point.
    """

    steps: int = 5
    learning_rate: float = 2e-3
    chamfer_weight: float = 1.0
    edge_weight: float = 0.01
    neighbour_search: str = "grid"
    max_points: int | None = 2000

    def __post_init__(self) -> None:
        if self.max_points is not None and self.max_points < 1:
            raise ValueError(f"max_points must be >= 1 or None, got {self.max_points}")
        if self.steps < 0:
            raise ValueError(f"steps must be >= 0, got {self.steps}")
        if not self.learning_rate > 0.0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate}")
        if self.chamfer_weight < 0.0 or self.edge_weight < 0.0:
            raise ValueError(
                "chamfer_weight and edge_weight must be >= 0, got "
                f"{self.chamfer_weight}, {self.edge_weight}"
            )
        if self.neighbour_search not in NEIGHBOUR_SEARCHES:
            raise ValueError(
                f"neighbour_search must be one of {NEIGHBOUR_SEARCHES}, "
                f"got {self.neighbour_search!r}"
            )


@dataclass(frozen=True)
class RefineResult:
    """The refined mesh and the objective around it.

    Attributes:
        vertices: (N, 3) refined mesh ``M̂ = M̂^GAT + δM̂``, in the frame of the input.
        objective_before: ``L_R`` of the input mesh.
        objective_after: ``L_R`` of the refined mesh.
        chamfer_before: ``L_Cham-R`` of the input mesh, metres.
        chamfer_after: ``L_Cham-R`` of the refined mesh, metres.
    """

    vertices: np.ndarray
    objective_before: float
    objective_after: float
    chamfer_before: float
    chamfer_after: float


ADAM_BETAS = (0.9, 0.999)
ADAM_EPSILON = 1e-8


def edge_length_loss(
    vertices: np.ndarray, edges: np.ndarray, rest_lengths: np.ndarray
) -> tuple[float, np.ndarray]:
    """``L_Edge-R`` (eq. 8), the mean absolute change of the edge lengths, and its gradient.

    Args:
        vertices: (N, 3) mesh, metres.
        edges: (E, 2) vertex indices.
        rest_lengths: (E,) lengths of the edges at rest, metres.

    Returns:
        ``(loss, gradient)``: metres, and the (N, 3) gradient with respect to ``vertices``.
    """
    delta = vertices[edges[:, 1]] - vertices[edges[:, 0]]
    lengths = np.linalg.norm(delta, axis=1)
    change = lengths - rest_lengths
    # d|l - r|/d(delta) = sign(l - r) delta / l (0 at l = r and for a zero-length edge)
    scale = np.divide(np.sign(change), lengths, out=np.zeros_like(lengths), where=lengths > 0.0)
    pull = delta * (scale / len(edges))[:, None]
    gradient = _sum_rows(edges[:, 1], pull, len(vertices)) - _sum_rows(
        edges[:, 0], pull, len(vertices)
    )
    return float(np.abs(change).mean()), gradient


def nearest_vertices(points: np.ndarray, vertices: np.ndarray, search: str) -> np.ndarray:
    """(M,) index of the nearest of the (N, 3) ``vertices`` to each of the (M, 3) ``points``."""
    if search == "grid":
        return GridIndex(vertices).query(points)[1][:, 0]
    if search == "kdtree":
        return cKDTree(vertices).query(points)[1]
    if search == "cdist":
        return cdist(points, vertices, "sqeuclidean").argmin(axis=1)
    raise ValueError(f"neighbour search must be one of {NEIGHBOUR_SEARCHES}, got {search!r}")


def chamfer_to_nearest(
    points: np.ndarray, vertices: np.ndarray, nearest: np.ndarray
) -> tuple[float, np.ndarray]:
    """``L_Cham-R`` (eq. 7) given each point's nearest vertex, and its gradient.

    Args:
        points: (M, 3) observed points, metres.
        vertices: (N, 3) mesh, metres.
        nearest: (M,) index of each point's nearest vertex (held fixed).

    Returns:
        ``(loss, gradient)``: the mean point-to-vertex distance, metres, and the (N, 3)
        gradient with respect to ``vertices``.
    """
    delta = vertices[nearest] - points
    distances = np.linalg.norm(delta, axis=1)
    scale = np.divide(
        1.0 / len(points), distances, out=np.zeros_like(distances), where=distances > 0.0
    )
    return float(distances.mean()), _sum_rows(nearest, delta * scale[:, None], len(vertices))


def _sum_rows(index: np.ndarray, rows: np.ndarray, count: int) -> np.ndarray:
    """(count, 3) sums of the (K, 3) ``rows`` grouped by their (K,) ``index``."""
    return np.column_stack([np.bincount(index, rows[:, k], count) for k in range(3)])


class MeshRefiner:
    """Refines predicted meshes of one template against observed point clouds.

    Args:
        template: gives the edges and their rest lengths for ``L_Edge-R``.
        config: steps, learning rate, weights and neighbour search.
    """

    def __init__(self, template: TemplateMesh, config: RefineConfig | None = None) -> None:
        self.config = config or RefineConfig()
        self.n_vertices = template.n_vertices
        self.edges = np.asarray(template.edges, dtype=np.int64)
        self.rest_lengths = np.asarray(template.rest_lengths, dtype=np.float64)

    def objective(self, vertices: np.ndarray, points: np.ndarray) -> tuple[float, float]:
        """``(L_R, L_Cham-R)`` of a mesh against a cloud."""
        mesh = np.asarray(vertices, dtype=np.float64)
        cloud = np.asarray(points, dtype=np.float64)
        total, chamfer, _ = self._objective(mesh, cloud)
        return total, chamfer

    def refine(self, vertices: np.ndarray, points: np.ndarray) -> RefineResult:
        """``M̂^GAT + δM̂`` after ``steps`` Adam steps on ``L_R``, with the objective around it.

        Args:
            vertices: (N, 3) predicted mesh ``M̂^GAT``, metres.
            points: (M, 3) observed cloud ``Q^SEG`` in the same frame, metres (M >= 1).
        """
        refined, before = self._optimise(vertices, points)
        after = self.objective(refined, self.thin(points))
        before = before or after
        return RefineResult(refined, before[0], after[0], before[1], after[1])

    def refine_vertices(self, vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
        """The refined (N, 3) mesh of :meth:`refine` alone (no objective evaluated after it)."""
        return self._optimise(vertices, points)[0]

    def thin(self, points: np.ndarray) -> np.ndarray:
        """The points the steps use: every k-th point so that at most ``max_points`` remain."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        limit = self.config.max_points
        if limit is None or len(points) <= limit:
            return points
        return points[:: -(-len(points) // limit)]

    def _optimise(
        self, vertices: np.ndarray, points: np.ndarray
    ) -> tuple[np.ndarray, tuple[float, float] | None]:
        """The refined mesh and ``(L_R, L_Cham-R)`` before the first step (None without steps)."""
        vertices = np.asarray(vertices, dtype=np.float64)
        points = self.thin(points)
        if vertices.shape != (self.n_vertices, 3):
            raise ValueError(f"expected a ({self.n_vertices}, 3) mesh, got {vertices.shape}")
        if len(points) == 0:
            raise ValueError("refinement needs at least one observed point")
        cfg = self.config
        mesh = vertices.copy()
        first, second = np.zeros_like(mesh), np.zeros_like(mesh)
        (beta_1, beta_2), before = ADAM_BETAS, None
        for step in range(1, cfg.steps + 1):
            total, chamfer, gradient = self._objective(mesh, points)
            if before is None:
                before = (total, chamfer)
            first = beta_1 * first + (1.0 - beta_1) * gradient
            second = beta_2 * second + (1.0 - beta_2) * gradient * gradient
            denominator = np.sqrt(second / (1.0 - beta_2**step)) + ADAM_EPSILON
            mesh -= (cfg.learning_rate / (1.0 - beta_1**step)) * first / denominator
        return mesh, before

    def _objective(self, mesh: np.ndarray, cloud: np.ndarray) -> tuple[float, float, np.ndarray]:
        """``(L_R, L_Cham-R, ∂L_R/∂mesh)``, each point's nearest vertex found anew."""
        nearest = nearest_vertices(cloud, mesh, self.config.neighbour_search)
        chamfer, chamfer_gradient = chamfer_to_nearest(cloud, mesh, nearest)
        edge, edge_gradient = edge_length_loss(mesh, self.edges, self.rest_lengths)
        weights = self.config.chamfer_weight, self.config.edge_weight
        total = weights[0] * chamfer + weights[1] * edge
        return total, chamfer, weights[0] * chamfer_gradient + weights[1] * edge_gradient
