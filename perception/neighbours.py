"""Exact k-nearest-neighbour search on a uniform grid of cells (numba, on two cores).

The clouds of this project are surfaces sampled a few millimetres apart (a voxelised fabric
cloud, a template mesh), searched once or a few times per frame with a small ``k``. Bucketing the
data points into cubic cells and searching the cells around each query, ring after ring, answers
such queries faster than scipy's ``cKDTree`` (measured on this project's 2-core VM, the 13
nearest neighbours of each point of a 6,000-point fabric cloud: 3.6-4.3 ms with the index built,
against 5.1-8.3 ms for the tree on both cores), and stays exact: a data point outside the block
of cells within Chebyshev distance ``r`` of the query's cell is at least ``r`` cell edges away,
so a query is done once its k-th distance is no longer than that. The distances are those
``cKDTree`` returns, bit for bit (the same arithmetic).

The cell edge only sets the speed, never the answer: :class:`GridIndex` picks it so that the
k-th neighbour of a point of a surface sampled like the data usually lies within one ring.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from perception.background import BackgroundThread

_PARALLEL_FROM = 3000
"""From this many queries on, half of them run on a second thread (below, waking it costs more
than it gains)."""


class GridIndex:
    """Data points bucketed into cubic cells for :meth:`query`.

    Args:
        data: (N >= 1, 3) finite points.
        k: the number of neighbours the queries will ask for; sets the cell edge.
        cell: edge of the cells; None picks it from the data's spacing (the bounding box's two
            largest sides over the point count, as for a sampled surface) and ``k``.
    """

    def __init__(self, data: np.ndarray, k: int = 1, cell: float | None = None) -> None:
        data = np.ascontiguousarray(data, dtype=np.float64)
        if data.ndim != 2 or data.shape[1] != 3 or len(data) == 0:
            raise ValueError(f"data must be (N >= 1, 3) points, got shape {data.shape}")
        if not np.all(np.isfinite(data)):
            raise ValueError("data must be finite")
        self.origin = data.min(axis=0)
        extent = data.max(axis=0) - self.origin
        if cell is None:
            sides = np.maximum(np.sort(extent)[1:], 1e-6)
            spacing = np.sqrt(sides[0] * sides[1] / len(data))
            # measured best here: about the spacing for k = 1, 2.4 spacings for k = 13
            cell = float(spacing * max(1.0, 1.2 * np.sqrt(k / np.pi)))
        if not (np.isfinite(cell) and cell > 0.0):
            raise ValueError(f"cell must be a finite edge > 0, got {cell}")
        # a grid with far more cells than points only costs memory: coarsen it
        while np.prod(np.floor(extent / cell) + 1.0) > max(8 * len(data), 4096):
            cell *= 2.0
        self.cell = cell
        keys = np.floor((data - self.origin) / cell).astype(np.int64)
        self.shape = keys.max(axis=0) + 1
        linear = (keys[:, 0] * self.shape[1] + keys[:, 1]) * self.shape[2] + keys[:, 2]
        self.order = np.argsort(linear, kind="stable")
        self.points = data[self.order]
        counts = np.bincount(linear, minlength=int(np.prod(self.shape)))
        self.starts = np.concatenate([[0], np.cumsum(counts)])

    def query(self, queries: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` nearest data points of every query point, nearest first.

        Args:
            queries: (M, 3) finite points.
            k: neighbours per query, at most the number of data points.

        Returns:
            ``(distances, indices)``: (M, k) Euclidean distances and (M, k) indices into the
            data (ties in any order), as scipy's ``cKDTree.query`` gives them for ``k > 1``.
        """
        queries = np.ascontiguousarray(queries, dtype=np.float64)
        if queries.ndim != 2 or queries.shape[1] != 3:
            raise ValueError(f"queries must be (M, 3) points, got shape {queries.shape}")
        if not np.all(np.isfinite(queries)):
            raise ValueError("queries must be finite")
        if not 1 <= k <= len(self.points):
            raise ValueError(f"k must lie in [1, {len(self.points)}], got {k}")
        distances = np.empty((len(queries), k))
        slots = np.empty((len(queries), k), dtype=np.int64)
        grid = (self.points, self.starts, self.shape, self.origin, self.cell)
        if len(queries) < _PARALLEL_FROM:
            _query_range(*grid, queries, distances, slots, 0, len(queries))
        else:
            # the first half on the worker thread, the second here (the kernel releases the GIL)
            middle = len(queries) // 2
            first = _WORKER.submit(_query_range, *grid, queries, distances, slots, 0, middle)
            _query_range(*grid, queries, distances, slots, middle, len(queries))
            first.result()
        return distances, self.order[slots]


_WORKER = BackgroundThread("grid-neighbours")


@njit(cache=True, nogil=True)
def _query_range(points, starts, shape, origin, cell, queries, distances, slots, first, last):
    """Fill rows ``first:last`` of ``distances`` and ``slots`` (rows of the sorted ``points``)."""
    k = distances.shape[1]
    best = np.empty(k)
    best_slot = np.empty(k, dtype=np.int64)
    for q in range(first, last):
        qx, qy, qz = queries[q, 0], queries[q, 1], queries[q, 2]
        cx = int(np.floor((qx - origin[0]) / cell))
        cy = int(np.floor((qy - origin[1]) / cell))
        cz = int(np.floor((qz - origin[2]) / cell))
        found = 0
        # rings nearer than the grid's nearest cell are empty: start at that ring
        radius = max(0, -cx, cx - shape[0] + 1, -cy, cy - shape[1] + 1, -cz, cz - shape[2] + 1)
        searched = radius - 1  # rings up to this Chebyshev radius are done
        while True:
            for x in range(max(cx - radius, 0), min(cx + radius, shape[0] - 1) + 1):
                for y in range(max(cy - radius, 0), min(cy + radius, shape[1] - 1) + 1):
                    column_searched = max(abs(x - cx), abs(y - cy)) <= searched
                    for z in range(max(cz - radius, 0), min(cz + radius, shape[2] - 1) + 1):
                        if column_searched and abs(z - cz) <= searched:
                            continue
                        cell_id = (x * shape[1] + y) * shape[2] + z
                        for slot in range(starts[cell_id], starts[cell_id + 1]):
                            dx = points[slot, 0] - qx
                            dy = points[slot, 1] - qy
                            dz = points[slot, 2] - qz
                            d2 = dx * dx + dy * dy + dz * dz
                            if found == k and d2 >= best[k - 1]:
                                continue
                            j = found if found < k else k - 1
                            while j > 0 and best[j - 1] > d2:
                                best[j] = best[j - 1]
                                best_slot[j] = best_slot[j - 1]
                                j -= 1
                            best[j] = d2
                            best_slot[j] = slot
                            if found < k:
                                found += 1
            searched = radius
            # a point outside the block is >= radius cells away (less a rounding allowance)
            reach = radius * cell * (1.0 - 1e-9)
            everything = (
                cx - radius <= 0
                and cy - radius <= 0
                and cz - radius <= 0
                and cx + radius >= shape[0] - 1
                and cy + radius >= shape[1] - 1
                and cz + radius >= shape[2] - 1
            )
            if everything or (found == k and best[k - 1] <= reach * reach):
                break
            radius += 1
        for j in range(k):
            distances[q, j] = np.sqrt(best[j])
            slots[q, j] = best_slot[j]
