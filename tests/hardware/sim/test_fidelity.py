"""The fabric is nearly inextensible: strain bounds in the fidelity scenarios (issue 23).

Real woven and knitted panels stretch by a fraction of a per cent under the loads a pad puts on
them; these bounds are what the simulator must keep to (``benchmarks/bench_fidelity.py`` prints
the numbers). Strain is ``L / L_0 - 1`` per template edge, sampled every 10 ms.
"""

import numpy as np
import pytest

from control.impedance import ImpedanceController
from hardware.sim import scenarios
from hardware.sim.materials import MATERIAL_PRESETS
from hardware.sim.physics import FabricTablePhysics, PhysicsConfig

MATERIAL = MATERIAL_PRESETS["default"]


@pytest.fixture
def table(template):
    return FabricTablePhysics(
        template,
        MATERIAL,
        PhysicsConfig(),
        pad_controllers=(ImpedanceController(), ImpedanceController()),
    )


def test_a_4_n_drag_strains_the_fabric_by_at_most_half_a_per_cent(table, template):
    result = scenarios.drag(table, template, fz_n=4.0)
    assert result.follow_ratio >= 0.95
    assert result.strain.p99 <= 0.005
    assert result.strain.max <= 0.01


@pytest.mark.parametrize("fz_n", [0.3, 0.2])
def test_a_stick_slip_drag_strains_no_edge_beyond_2_per_cent(table, template, fz_n):
    sliding = MATERIAL.drag_force_threshold(table.panel_weight_n, sliding=True)
    assert fz_n < MATERIAL.drag_force_threshold(table.panel_weight_n)
    result = scenarios.drag(table, template, fz_n)
    assert result.strain.max <= 0.02
    if fz_n < sliding:
        assert result.follow_ratio <= 0.2  # below the sliding threshold the pad slips


def test_a_compression_buckle_strains_no_edge_beyond_2_per_cent(table, template):
    result = scenarios.compression(table, template)
    assert result.ridge_height_m >= 0.01
    assert result.lowest_z_m >= 0.0
    assert result.strain.max <= 0.02


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("strain_limit", 0.0, "strain_limit must lie in"),
        ("strain_limit", 1.0, "strain_limit must lie in"),
        ("limit_sweeps", -1, "limit_sweeps must be an integer >= 0"),
        ("limit_sweeps", 2.5, "limit_sweeps must be an integer >= 0"),
        ("compression_ratio", 0.0, "compression_ratio must lie in"),
        ("compression_ratio", 1.5, "compression_ratio must lie in"),
    ],
)
def test_the_solver_settings_are_validated(field, value, message):
    with pytest.raises(ValueError, match=message):
        PhysicsConfig(**{field: value})


def test_without_strain_limiting_a_compression_buckle_stretches_the_fabric(template):
    """The guard's other side: the buckle's bound above is the strain limit's doing."""
    table = FabricTablePhysics(
        template,
        MATERIAL,
        PhysicsConfig(limit_sweeps=0),
        pad_controllers=(ImpedanceController(), ImpedanceController()),
    )
    assert scenarios.compression(table, template).strain.max > 0.02


def test_pads_pulled_apart_on_a_flat_panel_slip_rather_than_stretch_it(table, template):
    """Fabric taut between two gripping pads pulls them back: they slide over it."""
    pads = np.array([[-0.06, 0.0], [0.06, 0.0]])
    result = scenarios.pull_apart(table, template, template.vertices, pads)
    assert result.strain.max <= 0.02
    assert np.abs(result.end[:, :2] - template.vertices[:, :2]).max() <= 0.005
