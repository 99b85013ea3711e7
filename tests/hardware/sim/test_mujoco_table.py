"""The MuJoCo fabric table of the fidelity cross-check (skipped without mujoco)."""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from benchmarks.mujoco_table import MujocoFabricTable, effective_thickness  # noqa: E402
from control.impedance import ImpedanceController  # noqa: E402
from hardware.interfaces import ArmCommand  # noqa: E402
from hardware.sim import scenarios  # noqa: E402
from hardware.sim.materials import MATERIAL_PRESETS  # noqa: E402
from perception.template import default_template  # noqa: E402

MATERIAL = MATERIAL_PRESETS["default"]


@pytest.fixture(scope="module")
def template():
    return default_template()


@pytest.fixture(scope="module")
def table(template):
    return MujocoFabricTable(template, MATERIAL, (ImpedanceController(), ImpedanceController()))


def test_effective_thickness_keeps_membrane_and_bending_stiffness():
    young, thickness = effective_thickness(MATERIAL)
    nu = MATERIAL.poisson_ratio
    assert young * thickness == pytest.approx(MATERIAL.youngs_modulus_pa * MATERIAL.thickness_m)
    bending = young * thickness**3 / (12.0 * (1.0 - nu**2))
    assert bending == pytest.approx(MATERIAL.bending_stiffness_nm)


def test_cloth_has_the_template_vertices_and_mass(table, template):
    np.testing.assert_allclose(table.vertices, template.vertices, atol=1e-12)
    cloth_mass = table.model.body_mass.sum() - 2 * table.config.pad_mass_kg
    area = (
        0.5
        * np.linalg.norm(
            np.cross(
                template.vertices[template.faces[:, 1]] - template.vertices[template.faces[:, 0]],
                template.vertices[template.faces[:, 2]] - template.vertices[template.faces[:, 0]],
            ),
            axis=1,
        ).sum()
    )
    assert cloth_mass == pytest.approx(MATERIAL.areal_density_kg_m2 * area)


@pytest.mark.slow
def test_panel_at_rest_stays_flat(table, template):
    result = scenarios.rest(table, template, duration_s=0.2)
    assert result.drift_m < 1e-3
    assert result.strain.max < 1e-3


@pytest.mark.slow
def test_pressing_pad_reports_the_desired_force(table, template):
    centre = template.vertices[:, :2].mean(axis=0)
    table.reset(template.vertices, np.array([(*centre, 0.003), scenarios.PARKED]))
    table.apply(ArmCommand(fz=4.0), ArmCommand())
    table.step(0.2)
    forces = []
    for _ in range(50):
        table.step(table.config.tick_s)
        forces.append(table.pad_states()[0].force)
    mean = np.mean(forces, axis=0)
    assert mean[2] == pytest.approx(4.0, rel=0.1)
    assert np.hypot(mean[0], mean[1]) < 0.1
    assert table.pad_states()[1].fz == 0.0
