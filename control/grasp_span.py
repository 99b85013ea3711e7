"""How far apart two grasping pads may go without tearing the fabric between them.

While both pads press on the panel, the fabric between them can be pulled straight but not
beyond its rest length. The template gives that rest length directly: the rest distance between
the vertices under the two pads. Pulling a wrinkle out lengthens the pad distance up to it;
servoing a flat panel keeps the distance fixed (the safety filter's default band).
"""

from __future__ import annotations

import numpy as np

from perception.template import TemplateMesh


def grasp_span(
    template: TemplateMesh,
    vertices: np.ndarray,
    pads_xy: np.ndarray,
    max_stretch: float = 0.005,
    closest: float = 0.0,
) -> tuple[float, float]:
    """The (closest, farthest) pad distance the grasped fabric allows, m.

    Args:
        template: the panel template (rest geometry).
        vertices: (N, 3) estimated mesh in Σw.
        pads_xy: (2, 2) xy positions of the left and right pad.
        max_stretch: how much beyond the rest length the pads may pull, m.
        closest: the smallest distance to allow (the caller's own lower bound), m.

    Returns:
        ``(closest, rest + max_stretch)`` where ``rest`` is the rest distance between the mesh
        vertices nearest to the two pads.
    """
    if max_stretch < 0:
        raise ValueError(f"max_stretch must be >= 0 m, got {max_stretch}")
    xy = np.asarray(vertices, dtype=float)[:, :2]
    pads = np.asarray(pads_xy, dtype=float).reshape(2, 2)
    under = [int(np.argmin(np.linalg.norm(xy - pad, axis=1))) for pad in pads]
    rest = float(np.linalg.norm(np.subtract(*template.vertices[under, :2])))
    return closest, rest + max_stretch
