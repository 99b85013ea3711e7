"""Fixtures shared by every test package."""

import numpy as np
import pytest

from perception.outline import Outline
from perception.template import TemplateMesh, default_template


@pytest.fixture(scope="session")
def template() -> TemplateMesh:
    """The shipped 562-vertex T-shirt front panel."""
    return default_template()


@pytest.fixture(scope="session")
def rectangle() -> TemplateMesh:
    """A 0.4 m x 0.3 m rectangular panel with 150 vertices (keypoints: its four corners)."""
    corners = np.array([[0.0, 0.0], [0.4, 0.0], [0.4, 0.3], [0.0, 0.3]])
    return TemplateMesh.from_outline(Outline(corners, source="rectangle"), n_vertices=150)
