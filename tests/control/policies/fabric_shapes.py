"""Hand-made wrinkled meshes for testing the expert's geometry."""

import numpy as np


def ridge(vertices, height=0.03, width=0.025, centre_y=0.0):
    """Add one ridge along x at y = centre_y, drawing the fabric in across it (along y).

    Returns the new vertices and the total length drawn in.
    """
    local = np.array(vertices, dtype=float)
    y = local[:, 1] - centre_y
    grid = np.linspace(0.0, np.abs(y).max(), 4096)
    slope = -height * grid / width**2 * np.exp(-0.5 * (grid / width) ** 2)
    excess = np.sqrt(1 + slope**2) - 1
    drawn = np.concatenate([[0.0], np.cumsum(0.5 * (excess[1:] + excess[:-1]) * np.diff(grid))])
    y_new = y - np.sign(y) * np.interp(np.abs(y), grid, drawn)
    local[:, 1] = y_new + centre_y
    local[:, 2] += height * np.exp(-0.5 * (y_new / width) ** 2)
    return local, 2 * drawn[-1]


def folded_flap(vertices, fold_x=0.12, layer=0.01):
    """Fold the strip beyond x = fold_x back over the panel, one layer (``layer`` m) up.

    Returns the new vertices and the mask of the folded vertices.
    """
    local = np.array(vertices, dtype=float)
    flap = local[:, 0] > fold_x
    local[flap, 0] = 2 * fold_x - local[flap, 0]
    local[flap, 2] = layer
    return local, flap
