"""Tests of the garment-like outlines drawn at random for training across panels."""

import numpy as np
import pytest
import shapely

from perception.random_outlines import FAMILIES, MAX_SIDE_M, MIN_SIDE_M, random_outline
from perception.template import TemplateMesh


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_draws_valid_centred_outlines_within_the_size_bounds(family):
    for seed in range(12):
        outline = random_outline(seed, family)
        sides = np.ptp(outline.points, axis=0)
        assert sides.min() >= MIN_SIDE_M - 1e-9 and sides.max() <= MAX_SIDE_M + 1e-9
        middle = 0.5 * (outline.points.min(axis=0) + outline.points.max(axis=0))
        assert np.allclose(middle, 0.0, atol=1e-9)
        assert outline.polygon.is_valid and outline.name == f"random_{family}_{seed}"


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_no_family_looks_the_same_after_a_half_turn(family):
    for seed in range(6):
        polygon = random_outline(seed, family).polygon
        centre = polygon.centroid
        turned = shapely.affinity.rotate(polygon, 180.0, origin=centre)
        overlap = polygon.intersection(turned).area / polygon.union(turned).area
        assert overlap < 0.97, f"{family} seed {seed}: IoU with its half turn {overlap:.3f}"


def test_the_same_seed_draws_the_same_outline_and_the_families_all_occur():
    assert np.array_equal(random_outline(3).points, random_outline(3).points)
    assert not np.array_equal(random_outline(3).points, random_outline(4).points)
    assert {random_outline(seed).name.split("_")[1] for seed in range(40)} == set(FAMILIES)


def test_drawn_outlines_mesh_into_templates():
    for seed in range(10):
        template = TemplateMesh.from_outline(random_outline(seed), n_vertices=120)
        assert template.n_vertices == 120 and len(template.keypoints) >= 2


def test_an_unknown_family_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="unknown outline family 'cape'.*bodice"):
        random_outline(0, "cape")
