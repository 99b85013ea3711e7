"""The residual correction ``δM̂``: a few Adam steps on a one-sided Chamfer loss (eq. 7 to 9).

Starting from the GAT's mesh ``M̂^GAT``, :class:`MeshRefiner` minimises

    ``L_R = λ_Cham-R L_Cham-R + λ_Edge-R L_Edge-R``

over a per-vertex offset ``ΔM`` (initially zero), where ``L_Cham-R`` is the mean distance from
each point of ``Q^SEG`` to its nearest mesh vertex (eq. 7) and ``L_Edge-R`` the mean absolute
change of the template's edge lengths (eq. 8). The method's defaults: five steps, learning rate
2e-3, ``λ_Cham-R = 1`` and ``λ_Edge-R = 0.01``.

Each step finds every point's nearest vertex without gradients (scipy's ``cKDTree`` by default,
or ``torch.cdist``; both vectorised) and then differentiates the distances to the gathered
vertices, which is the gradient of the min in eq. 7 almost everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from perception.template import TemplateMesh

NEIGHBOUR_SEARCHES = ("kdtree", "cdist")


@dataclass(frozen=True)
class RefineConfig:
    """Settings of the refinement.

    Attributes:
        steps: Adam steps per observation (0 disables the refinement).
        learning_rate: Adam learning rate, metres per step at most about.
        chamfer_weight: ``λ_Cham-R``.
        edge_weight: ``λ_Edge-R``.
        neighbour_search: ``"kdtree"`` (scipy) or ``"cdist"`` (torch) for the nearest vertices.
        max_points: a larger cloud is thinned to at most this many points by a fixed stride
            before the steps (the cost of a step is the nearest-vertex search of every point;
            the mean in eq. 7 needs far fewer points than a voxelised frame gives). None uses
            every point.
    """

    steps: int = 5
    learning_rate: float = 2e-3
    chamfer_weight: float = 1.0
    edge_weight: float = 0.01
    neighbour_search: str = "kdtree"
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


def edge_length_loss(
    vertices: torch.Tensor, edges: torch.Tensor, rest_lengths: torch.Tensor
) -> torch.Tensor:
    """``L_Edge-R`` (eq. 8): mean absolute change of the edge lengths, metres."""
    lengths = torch.linalg.vector_norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], dim=-1)
    return (lengths - rest_lengths).abs().mean()


def nearest_vertices(points: torch.Tensor, vertices: torch.Tensor, search: str) -> torch.Tensor:
    """(M,) index of the nearest vertex of every point (no gradient)."""
    if search == "kdtree":
        tree = cKDTree(vertices.detach().cpu().numpy())
        _, index = tree.query(points.detach().cpu().numpy())
        return torch.from_numpy(np.asarray(index, dtype=np.int64)).to(points.device)
    if search == "cdist":
        with torch.no_grad():
            return torch.cdist(points, vertices).argmin(dim=1)
    raise ValueError(f"neighbour search must be one of {NEIGHBOUR_SEARCHES}, got {search!r}")


def chamfer_to_nearest(
    points: torch.Tensor, vertices: torch.Tensor, nearest: torch.Tensor
) -> torch.Tensor:
    """``L_Cham-R`` (eq. 7) given each point's nearest vertex: mean point-to-vertex distance."""
    return torch.linalg.vector_norm(vertices[nearest] - points, dim=-1).mean()


class MeshRefiner:
    """Refines predicted meshes of one template against observed point clouds.

    Args:
        template: gives the edges and their rest lengths for ``L_Edge-R``.
        config: steps, learning rate, weights and neighbour search.
    """

    def __init__(self, template: TemplateMesh, config: RefineConfig | None = None) -> None:
        self.config = config or RefineConfig()
        self.n_vertices = template.n_vertices
        self.edges = torch.as_tensor(template.edges, dtype=torch.long)
        self.rest_lengths = torch.as_tensor(template.rest_lengths, dtype=torch.float64)

    def objective(self, vertices: np.ndarray, points: np.ndarray) -> tuple[float, float]:
        """``(L_R, L_Cham-R)`` of a mesh against a cloud."""
        mesh = torch.as_tensor(np.asarray(vertices, dtype=np.float64))
        cloud = torch.as_tensor(np.asarray(points, dtype=np.float64))
        nearest = nearest_vertices(cloud, mesh, self.config.neighbour_search)
        total, chamfer = self._objective(mesh, cloud, nearest)
        return float(total), float(chamfer)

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
        mesh = torch.from_numpy(vertices)
        cloud = torch.from_numpy(points)
        offset = torch.zeros_like(mesh, requires_grad=True)
        optimiser = torch.optim.Adam([offset], lr=cfg.learning_rate)
        before = None
        for _ in range(cfg.steps):
            current = mesh + offset
            nearest = nearest_vertices(cloud, current, cfg.neighbour_search)
            total, chamfer = self._objective(current, cloud, nearest)
            if before is None:
                before = (float(total.detach()), float(chamfer.detach()))
            optimiser.zero_grad()
            total.backward()
            optimiser.step()
        return (mesh + offset).detach().numpy(), before

    def _objective(
        self, mesh: torch.Tensor, cloud: torch.Tensor, nearest: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        chamfer = chamfer_to_nearest(cloud, mesh, nearest)
        edge = edge_length_loss(mesh, self.edges, self.rest_lengths)
        return self.config.chamfer_weight * chamfer + self.config.edge_weight * edge, chamfer
