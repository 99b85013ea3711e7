"""The fidelity scenarios' measurements (``hardware.sim.scenarios``)."""

import numpy as np
import pytest

from control.impedance import ImpedanceController
from hardware.sim import scenarios
from hardware.sim.materials import MATERIAL_PRESETS
from hardware.sim.physics import FabricTablePhysics


def test_edge_strains_are_zero_on_the_template_and_measure_stretch(template):
    np.testing.assert_allclose(scenarios.edge_strains(template.vertices, template), 0.0, atol=1e-12)
    stretched = template.vertices * np.array([1.01, 1.0, 1.0])
    strains = scenarios.edge_strains(stretched, template)
    assert strains.min() >= 0.0
    assert strains.max() == pytest.approx(0.01, rel=1e-6)


def test_a_panel_at_rest_neither_drifts_nor_strains(template):
    table = FabricTablePhysics(
        template,
        MATERIAL_PRESETS["default"],
        pad_controllers=(ImpedanceController(), ImpedanceController()),
    )
    result = scenarios.rest(table, template, duration_s=0.5)
    assert result.drift_m <= 1e-4
    assert result.strain.max <= 1e-3


def test_a_scenario_needs_a_phase(template):
    table = FabricTablePhysics(template, MATERIAL_PRESETS["default"])
    with pytest.raises(ValueError, match="at least one phase"):
        scenarios.run(table, template, np.zeros((2, 3)), [])
