"""How far apart two grasping pads may go without tearing the fabric between them.

While both pads press on the panel, the fabric between them can be pulled straight but not
beyond its rest length. The template gives that rest length directly: the rest distance between
the vertices under the two pads. Pulling a wrinkle out lengthens the pad distance up to it;
servoing a flat panel keeps the distance fixed (the safety filter's default band).

Where the fabric lies in layers (a fold, a rolled edge), the vertex nearest to a pad in the
plane may belong to the lower layer, which the pad does not hold; the pad holds the top layer.
So the grasped vertex is the one nearest to the pad among the topmost vertices within the
pad's footprint.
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
    pad_radius: float = 0.02,
    layer_thickness: float = 0.003,
) -> tuple[float, float]:
    """The (closest, farthest) pad distance the grasped fabric allows, m.

    Args:
        template: the panel template (rest geometry).
        vertices: (N, 3) estimated mesh in Σw.
        pads_xy: (2, 2) xy positions of the left and right pad.
        max_stretch: how much beyond the rest length the pads may pull, m.
        closest: the smallest distance to allow (the caller's own lower bound), m.
        pad_radius: vertices this close to a pad (in the plane) lie under it, m.
        layer_thickness: vertices under a pad within this of the highest one form the top
            layer, which the pad holds, m.

    Returns:
        ``(closest, rest + max_stretch)`` where ``rest`` is the rest distance between the
        vertices the two pads hold (see :func:`grasped_vertex`).
    """
    if max_stretch < 0:
        raise ValueError(f"max_stretch must be >= 0 m, got {max_stretch}")
    pads = np.asarray(pads_xy, dtype=float).reshape(2, 2)
    under = [grasped_vertex(vertices, pad, pad_radius, layer_thickness) for pad in pads]
    rest = float(np.linalg.norm(np.subtract(*template.vertices[under, :2])))
    return closest, rest + max_stretch


def grasped_vertex(
    vertices: np.ndarray, pad_xy: np.ndarray, pad_radius: float, layer_thickness: float
) -> int:
    """The vertex a pad at ``pad_xy`` holds: nearest to it among the top layer under it.

    Without any vertex within ``pad_radius``, the nearest vertex in the plane.
    """
    vertices = np.asarray(vertices, dtype=float)
    distance = np.linalg.norm(vertices[:, :2] - np.asarray(pad_xy, dtype=float), axis=1)
    under = distance <= pad_radius
    if np.any(under):
        top = vertices[under, 2].max()
        distance = np.where(under & (vertices[:, 2] >= top - layer_thickness), distance, np.inf)
    return int(np.argmin(distance))
