"""A panel outline: the closed CAD boundary polygon in metres, with named keypoints.

:mod:`perception.outline` reads and writes outline files; :mod:`perception.template` meshes an
outline into the template.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
"""Metres per unit for the units an outline may be given in."""


class OutlineError(ValueError):
    """An outline file cannot be used; the message names the file and the problem."""

    def __init__(self, source: str | Path, problem: str) -> None:
        super().__init__(f"{source}: {problem}")
        self.source = str(source)
        self.problem = problem


@dataclass(frozen=True)
class Outline:
    """A closed panel outline in metres.

    Attributes:
        points: (M, 2) polygon vertices, counter-clockwise, without repeating the first point.
        keypoints: named positions (2,) in the same frame, metres.
        source: where the outline came from, for messages.
        name: a name for the panel (a pattern piece's ``<file>_<piece>_<size>``), or None for
            the source file's stem.
    """

    points: np.ndarray
    keypoints: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = "<memory>"
    name: str | None = None

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2:
            raise OutlineError(self.source, f"outline must be (M, 2) points, got {points.shape}")
        if len(points) > 1 and np.allclose(points[0], points[-1]):
            points = points[:-1]
        if len(points) < 3:
            raise OutlineError(self.source, f"outline needs at least 3 points, got {len(points)}")
        if not np.all(np.isfinite(points)):
            raise OutlineError(self.source, "outline has non-finite coordinates")
        polygon = shapely.Polygon(points)
        if not polygon.is_valid:
            reason = shapely.is_valid_reason(polygon)
            raise OutlineError(
                self.source, f"outline is self-intersecting or degenerate ({reason})"
            )
        if polygon.area <= 0.0:
            raise OutlineError(self.source, "outline encloses no area")
        if not polygon.exterior.is_ccw:
            points = points[::-1].copy()
        keypoints = {k: np.asarray(v, dtype=float).reshape(2) for k, v in self.keypoints.items()}
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "keypoints", keypoints)

    @property
    def polygon(self) -> shapely.Polygon:
        """The outline as a shapely polygon."""
        return shapely.Polygon(self.points)

    @property
    def area(self) -> float:
        """Enclosed area in m²."""
        return float(self.polygon.area)

    @property
    def centroid(self) -> np.ndarray:
        """Area centroid (2,) in metres."""
        c = self.polygon.centroid
        return np.array([c.x, c.y])

    def transformed(self, scale: float = 1.0, offset: np.ndarray | None = None) -> Outline:
        """The outline and its keypoints as ``scale * (p + offset)``."""
        shift = np.zeros(2) if offset is None else np.asarray(offset, dtype=float)
        return Outline(
            scale * (self.points + shift),
            {k: scale * (v + shift) for k, v in self.keypoints.items()},
            self.source,
            self.name,
        )

    def corners(self, min_turn_deg: float = 30.0) -> np.ndarray:
        """Indices of high-curvature outline vertices (turning angle above ``min_turn_deg``)."""
        incoming = self.points - np.roll(self.points, 1, axis=0)
        outgoing = np.roll(self.points, -1, axis=0) - self.points
        turn = np.arctan2(
            incoming[:, 0] * outgoing[:, 1] - incoming[:, 1] * outgoing[:, 0],
            np.einsum("ij,ij->i", incoming, outgoing),
        )
        return np.flatnonzero(np.abs(np.degrees(turn)) > min_turn_deg)
