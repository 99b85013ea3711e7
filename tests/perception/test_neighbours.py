"""Tests of the exact grid k-nearest-neighbour search against scipy's k-d tree."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

import perception.neighbours as neighbours
from perception.neighbours import GridIndex


def _clouds():
    rng = np.random.default_rng(0)
    surface = rng.uniform(-0.3, 0.3, (3000, 3)) * [1.0, 0.8, 0.02]
    yield "surface", surface, surface
    volume = rng.uniform(-1.0, 1.0, (2000, 3))
    yield "volume, outside queries", volume, rng.uniform(-3.0, 3.0, (500, 3))
    line = np.column_stack([np.linspace(0, 1, 400), np.zeros(400), np.zeros(400)])
    yield "collinear", line, rng.uniform(-0.2, 1.2, (300, 3))
    duplicates = np.repeat(rng.uniform(0, 0.1, (50, 3)), 4, axis=0)
    yield "duplicates", duplicates, duplicates
    yield "one point", np.array([[0.1, 0.2, 0.3]]), rng.normal(0, 1, (20, 3))


@pytest.mark.parametrize("k", [1, 13])
@pytest.mark.parametrize("parallel_from", [1, 10**9])
def test_distances_are_those_of_a_kd_tree_bit_for_bit(k, parallel_from, monkeypatch):
    monkeypatch.setattr(neighbours, "_PARALLEL_FROM", parallel_from)
    for name, data, queries in _clouds():
        kk = min(k, len(data))
        expected, _ = cKDTree(data).query(queries, k=kk)
        distances, indices = GridIndex(data, kk).query(queries, kk)
        expected = expected.reshape(len(queries), kk)
        np.testing.assert_array_equal(distances, expected, err_msg=name)
        # the indices name points at those distances (ties may pick other points)
        actual = np.linalg.norm(data[indices] - queries[:, None, :], axis=-1)
        np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-15, err_msg=name)


@pytest.mark.parametrize("cell", [1e-4, 0.05, 10.0])
def test_any_cell_edge_gives_the_same_answer(cell):
    rng = np.random.default_rng(1)
    data, queries = rng.uniform(-0.2, 0.2, (800, 3)), rng.uniform(-0.3, 0.3, (200, 3))
    expected, _ = cKDTree(data).query(queries, k=5)
    np.testing.assert_array_equal(GridIndex(data, 5, cell=cell).query(queries, 5)[0], expected)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match=r"\(N >= 1, 3\)"):
        GridIndex(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="finite"):
        GridIndex(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match="cell"):
        GridIndex(np.zeros((3, 3)), cell=0.0)
    index = GridIndex(np.eye(3))
    with pytest.raises(ValueError, match=r"k must lie in \[1, 3\]"):
        index.query(np.zeros((1, 3)), k=4)
    with pytest.raises(ValueError, match=r"\(M, 3\)"):
        index.query(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="finite"):
        index.query(np.array([[np.inf, 0.0, 0.0]]))
