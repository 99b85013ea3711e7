"""Physical sanity of the simulated fabric table (cloth, table friction, pressing pads)."""

import dataclasses

import numpy as np
import pytest

from control.impedance import ImpedanceController
from hardware.interfaces import ArmCommand, PadLawController
from hardware.sim.initial_states import (
    NECKLINE_ORIENTATIONS_DEG,
    InitialStateConfig,
    random_wrinkled_state,
)
from hardware.sim.materials import (
    MATERIAL_PRESETS,
    YARN_BENDING_FACTOR,
    FabricMaterial,
    load_material,
)
from hardware.sim.physics import FabricTablePhysics, PhysicsConfig
from perception.metrics import flatness

MATERIAL = MATERIAL_PRESETS["default"]
HOVER = ArmCommand()
PARKED = (0.3, 0.3, 0.05)  # a pad hovering off the panel
LOW_Z = 0.003  # pads start just above the fabric so they land quickly
SPEED = 0.05  # m/s


def _physics(template, material=MATERIAL, seed=0, **config):
    return FabricTablePhysics(
        template,
        material,
        PhysicsConfig(**config),
        pad_controllers=(ImpedanceController(), ImpedanceController()),
        seed=seed,
    )


def _drag(physics, template, fz, duration_s=1.0):
    """Press one pad with ``fz`` at the panel centre and drag it along +x.

    The speed ramps up over 0.5 s (as the smoothed profiles do), so the panel's inertia does not
    add to its friction.

    Returns:
        (pad travel, mean travel of the vertices that started under the pad, pad state while
        dragging), metres and an ArmState.
    """
    physics.reset(template.vertices, pad_positions=np.array([(0.0, 0.0, LOW_Z), PARKED]))
    physics.apply(ArmCommand(fz=fz), HOVER)
    physics.step(0.5)
    start, pad_start = physics.vertices, physics.pad_poses()[0, :2]
    under = np.linalg.norm(start[:, :2] - pad_start, axis=1) <= 0.01
    assert under.sum() >= 1
    for k in range(1, 11):
        physics.apply(ArmCommand(vx=SPEED * k / 10, fz=fz), HOVER)
        physics.step(0.05)
    physics.apply(ArmCommand(vx=SPEED, fz=fz), HOVER)
    physics.step(duration_s)
    dragging = physics.pad_states()[0]
    physics.apply(ArmCommand(fz=fz), HOVER)
    physics.step(0.2)
    travel = float(np.linalg.norm(physics.pad_poses()[0, :2] - pad_start))
    moved = float(np.mean(physics.vertices[under, 0] - start[under, 0]))
    return travel, moved, dragging


def test_a_flat_panel_at_rest_stays_flat_for_10_s(template):
    physics = _physics(template)  # pads hover at home
    start, energy = physics.vertices, physics.energy()
    for _ in range(20):
        physics.step(0.5)
        assert np.abs(physics.vertices - start).max() <= 1e-4  # no drift or jitter > 0.1 mm
        assert physics.energy() <= energy * (1 + 1e-4)
    assert physics.time == pytest.approx(10.0)
    assert flatness(physics.vertices) == 1.0


def test_energy_stays_bounded_when_the_panel_falls_and_settles(template):
    physics = FabricTablePhysics(template, MATERIAL)  # no pads
    physics.reset(template.vertices + [0.0, 0.0, 0.05])
    dropped = physics.energy()
    assert dropped == pytest.approx(physics.panel_weight_n * 0.05, rel=0.01)
    energies = []
    for _ in range(30):
        physics.step(0.05)
        energies.append(physics.energy())
        assert physics.vertices[:, 2].min() >= 0.0
    assert max(energies) <= dropped * 1.001  # nothing gains energy
    assert energies[-1] < 0.05 * dropped  # landed and came to rest
    assert np.abs(physics.velocities).max() < 1e-3


def test_energy_decays_after_the_pads_let_go(template, ridge):
    physics = _physics(template)
    physics.reset(ridge["pressed"], pad_positions=ridge["pads"])
    physics.apply(HOVER, HOVER)
    energies = []
    for _ in range(10):
        physics.step(0.2)
        energies.append(physics.energy())
    assert np.all(np.isfinite(energies))
    assert energies[-1] <= energies[0]
    assert np.all(np.diff(energies[3:]) <= 1e-4)  # once clear of the pads, it only settles


def test_a_pad_pressing_with_4_n_drags_the_fabric_under_it(template):
    physics = _physics(template)
    travel, moved, dragging = _drag(physics, template, fz=4.0)
    assert travel == pytest.approx(SPEED * 1.25, rel=0.1)
    assert moved >= 0.9 * travel
    # the wrist reports the pressing force and the drag: table friction on pad load + panel
    assert dragging.fz == pytest.approx(4.0, rel=0.05)
    drag = MATERIAL.table_kinetic_friction * (4.0 + physics.panel_weight_n)
    assert -dragging.force[0] == pytest.approx(drag, rel=0.1)


@pytest.mark.parametrize("name", ["default", "polyester_thin", "cotton_light"])
def test_the_slip_threshold_separates_dragging_from_slipping(template, name):
    material = MATERIAL_PRESETS[name]
    physics = _physics(template, material)
    weight = physics.panel_weight_n
    mu_ts, mu_tk = material.table_static_friction, material.table_kinetic_friction
    mu_ps = material.pad_static_friction
    threshold = material.drag_force_threshold(weight)
    sliding = material.drag_force_threshold(weight, sliding=True)
    assert threshold == pytest.approx(mu_ts * weight / (mu_ps - mu_ts))
    assert sliding == pytest.approx(mu_tk * weight / (mu_ps - mu_tk))
    assert sliding < threshold
    travel, moved, _ = _drag(physics, template, fz=1.1 * threshold)
    assert moved >= 0.9 * travel, "just above the threshold the pad drags the fabric"
    travel, moved, _ = _drag(physics, template, fz=0.9 * sliding)
    assert moved <= 0.2 * travel, "just below the sliding threshold the pad slips"
    travel, moved, _ = _drag(physics, template, fz=0.5 * threshold)
    assert moved <= 0.1 * travel, "well below it the panel stays"


def test_a_lifted_pad_does_not_move_the_fabric(template):
    physics = _physics(template)
    physics.reset(template.vertices, pad_positions=np.array([(-0.15, 0.0, 0.05), PARKED]))
    start = physics.vertices
    physics.apply(ArmCommand(vx=0.15, vy=0.02, wz=0.5), HOVER)  # sweeps across the panel
    physics.step(2.0)
    assert physics.pad_poses()[0, 0] > 0.1
    assert np.abs(physics.vertices - start).max() <= 1e-4
    state = physics.pad_states()[0]
    assert state.fz == 0.0 and np.abs(state.force).max() == 0.0
    assert not physics.contact[0].pressing and physics.contact[0].held_vertices.size == 0


@pytest.fixture(scope="module")
def ridge(template):
    """Two pads press 4 N at x = ±0.12 m, slide 0.06 m each towards each other, then lift."""
    physics = _physics(template)
    pads = np.array([(-0.12, 0.0, LOW_Z), (0.12, 0.0, LOW_Z)])
    physics.reset(template.vertices, pad_positions=pads)
    physics.apply(ArmCommand(fz=4.0), ArmCommand(fz=4.0))
    physics.step(0.3)
    physics.apply(ArmCommand(vx=SPEED, fz=4.0), ArmCommand(vx=-SPEED, fz=4.0))
    lowest = np.inf
    for _ in range(12):
        physics.step(0.1)
        lowest = min(lowest, physics.vertices[:, 2].min())
    physics.apply(ArmCommand(fz=4.0), ArmCommand(fz=4.0))
    physics.step(0.2)
    pressed, pads = physics.vertices, physics.pad_poses()[:, :3]
    holding = [c.pressing and c.held_vertices.size > 0 for c in physics.contact]
    physics.apply(HOVER, HOVER)
    physics.step(2.0)
    return {
        "pressed": pressed,
        "pads": pads,
        "holding": holding,
        "lowest": lowest,
        "lifted": physics.vertices,
        "lifted_pads": physics.pad_poses()[:, :2],
    }


def test_pushing_two_pressed_pads_together_buckles_the_panel(ridge):
    assert all(ridge["holding"])
    assert ridge["pressed"][:, 2].max() >= 0.010  # a wrinkle of at least 10 mm
    np.testing.assert_allclose(ridge["pads"][:, 0], [-0.06, 0.06], atol=0.005)
    assert ridge["lowest"] >= 0.0  # no vertex below the table


def test_a_ridge_mostly_persists_after_the_pads_lift(ridge):
    height = ridge["pressed"][:, 2].max()
    assert ridge["lifted"][:, 2].max() >= 0.7 * height
    assert flatness(ridge["lifted"]) <= 0.8
    assert ridge["lifted"][:, 2].min() >= 0.0


def _band_height(vertices, pads):
    """Largest height of the strip |y| < 0.05 m between the two pads, m."""
    between = (vertices[:, 0] > pads[0, 0]) & (vertices[:, 0] < pads[1, 0])
    return float(vertices[between & (np.abs(vertices[:, 1]) < 0.05), 2].max())


def test_pulling_apart_across_a_ridge_flattens_it(template, ridge):
    physics = _physics(template)
    pads = np.column_stack([ridge["lifted_pads"], [LOW_Z, LOW_Z]])
    physics.reset(ridge["lifted"], pad_positions=pads)
    before = _band_height(ridge["lifted"], pads)
    physics.apply(ArmCommand(fz=4.0), ArmCommand(fz=4.0))
    physics.step(0.3)
    assert all(c.pressing for c in physics.contact)
    physics.apply(ArmCommand(vx=-SPEED, fz=4.0), ArmCommand(vx=SPEED, fz=4.0))
    physics.step(1.1)
    physics.apply(HOVER, HOVER)
    physics.step(0.5)
    after = physics.vertices
    # the pads only grip a 50 mm strip, so a far part of the ridge may keep a low wrinkle
    assert before >= 0.02
    assert _band_height(after, physics.pad_poses()) <= 0.35 * before
    assert flatness(after) >= max(0.9, flatness(ridge["lifted"]) + 0.15)
    assert after[:, 2].min() >= 0.0


def test_the_same_seed_gives_bit_identical_meshes(template):
    runs = []
    for seed in (4, 4, 5):
        physics = _physics(template, seed=seed)
        _drag(physics, template, fz=4.0, duration_s=0.3)
        runs.append(physics.vertices)
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])  # the seed draws the surface roughness


def test_random_wrinkled_states_are_bit_identical_for_a_seed(template):
    quick = InitialStateConfig(min_manipulations=1, max_manipulations=2, final_settle_s=0.3)
    first, again, other = (
        random_wrinkled_state(template, MATERIAL, seed=s, config=quick) for s in (7, 7, 8)
    )
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


class _PythonLaw:
    """An impedance law the kernel cannot run itself: the per-tick Python path."""

    def __init__(self):
        self._law = ImpedanceController()

    def wrench(self, pose, twist, setpoint_pose, setpoint_twist, measured_fz, desired_fz):
        return self._law.wrench(pose, twist, setpoint_pose, setpoint_twist, measured_fz, desired_fz)


def test_the_kernel_runs_the_pad_law_exactly_as_python_does(template):
    # force noise, a twist profile, a workspace clamp and a clipped force: every branch of the law
    # (odd twists: a product rounded on its own or fused into the sum differs in the last bit)
    profile = np.random.default_rng(1).uniform(-0.05, 0.05, (40, 3))
    runs = []
    for laws in ((ImpedanceController(), ImpedanceController()), (_PythonLaw(), _PythonLaw())):
        physics = FabricTablePhysics(
            template, MATERIAL, PhysicsConfig(force_noise_std_n=0.05), pad_controllers=laws, seed=3
        )
        physics.reset(
            template.vertices, pad_positions=np.array([(-0.1, 0.0, LOW_Z), (0.58, 0.1, 0.05)])
        )
        physics.apply(ArmCommand(fz=3.0), ArmCommand(vx=0.2, fz=25.0))
        physics.step(0.4)
        physics.apply(ArmCommand(fz=3.0, profile=profile), ArmCommand(vx=0.2, fz=25.0))
        physics.step(0.3)
        runs.append((physics.vertices, physics.pad_poses(), physics.limits))
    assert isinstance(ImpedanceController(), PadLawController)
    assert not isinstance(_PythonLaw(), PadLawController)
    (vertices, poses, limits), (python_vertices, python_poses, python_limits) = runs
    np.testing.assert_array_equal(vertices, python_vertices)
    np.testing.assert_array_equal(poses, python_poses)
    assert limits == python_limits and limits[1].workspace and limits[1].force


def _rotation_deg(state, reference):
    """Best-fit planar rotation taking ``reference`` onto ``state`` (both centred), degrees."""
    a = reference[:, :2] - reference[:, :2].mean(axis=0)
    b = state[:, :2] - state[:, :2].mean(axis=0)
    cross = np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    return float(np.degrees(np.arctan2(cross, np.sum(a * b))))


def _folded(vertices, faces, height):
    """Whether a triangle lies flipped in the top view within ``height`` of the table."""
    a, b, c = (vertices[faces[:, k], :2] for k in range(3))
    signed = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    return bool(np.any((signed <= 0) & (vertices[faces, 2].mean(axis=1) < height)))


@pytest.mark.parametrize("neckline_deg", NECKLINE_ORIENTATIONS_DEG)
def test_initial_states_are_wrinkled_unfolded_and_in_view(template, neckline_deg):
    config = InitialStateConfig()
    position = (0.03, -0.02)
    state = random_wrinkled_state(
        template, MATERIAL, seed=11, x=position[0], y=position[1], neckline_deg=neckline_deg
    )
    assert state.shape == template.vertices.shape
    assert config.min_flatness <= flatness(state) <= config.max_flatness
    assert state[:, 2].max() >= 0.01 and state[:, 2].min() >= 0.0
    assert not _folded(state, template.faces, config.fold_height_m)
    half_x, half_y = config.field_of_view_half_extent_m
    assert np.abs(state[:, 0]).max() <= half_x and np.abs(state[:, 1]).max() <= half_y
    np.testing.assert_allclose(state[:, :2].mean(axis=0), position, atol=1e-9)
    turn = (_rotation_deg(state, template.vertices) - neckline_deg + 180.0) % 360.0 - 180.0
    assert abs(turn) < 1e-6


def test_the_pads_report_their_limits(template):
    physics = _physics(template)
    physics.reset(template.vertices, pad_positions=np.array([(0.55, 0.0, 0.05), PARKED]))
    physics.apply(ArmCommand(vx=0.5), ArmCommand(fz=30.0))
    physics.step(0.3)
    left, right = physics.limits
    assert left.workspace and right.force and not right.workspace
    assert physics.pad_poses()[0, 0] <= PhysicsConfig().workspace_max[0]


def test_material_presets_span_the_methods_range():
    for material in MATERIAL_PRESETS.values():
        assert 0.23e-3 <= material.thickness_m <= 0.40e-3
        assert 0.14 <= material.areal_density_kg_m2 <= 0.23
        assert 12.43e6 <= material.youngs_modulus_pa <= 21.81e6
        assert 0 < material.bending_stiffness_nm < 1e-5
        assert material.slip_threshold_ratio < 2.0  # a few newtons of pressing always drag
    thinnest = min(m.thickness_m for m in MATERIAL_PRESETS.values())
    thickest = max(m.thickness_m for m in MATERIAL_PRESETS.values())
    assert (thinnest, thickest) == (0.23e-3, 0.40e-3)
    assert load_material("cotton_light") is MATERIAL_PRESETS["cotton_light"]


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"thickness_m": 0.0}, "thickness_m must be a finite number > 0"),
        ({"areal_density_kg_m2": float("nan")}, "areal_density_kg_m2"),
        ({"youngs_modulus_pa": -1.0}, "youngs_modulus_pa"),
        ({"poisson_ratio": 0.5}, r"poisson_ratio must lie in \[0, 0.5\)"),
        ({"table_static_friction": -0.1}, "table_static_friction must be a finite number >= 0"),
        ({"table_kinetic_friction": 0.6}, "table_kinetic_friction must be <= table_static"),
        ({"pad_kinetic_friction": 1.2}, "pad_kinetic_friction must be <= pad_static"),
        ({"bending_stiffness_nm": 0.0}, "bending_stiffness_nm must be > 0"),
        ({"damping_per_s": float("inf")}, "damping_per_s"),
    ],
)
def test_material_validation_names_the_broken_constraint(fields, message):
    with pytest.raises(ValueError, match=message):
        FabricMaterial(**fields)


def test_bending_stiffness_is_derived_from_the_yarn_factor():
    material = FabricMaterial(thickness_m=0.3e-3, youngs_modulus_pa=2e7, poisson_ratio=0.3)
    plate = 2e7 * 0.3e-3**3 / (12 * (1 - 0.3**2))
    assert material.bending_stiffness_nm == pytest.approx(YARN_BENDING_FACTOR * plate)
    assert dataclasses.replace(material, bending_stiffness_nm=2e-6).bending_stiffness_nm == 2e-6
    grips_less = FabricMaterial(pad_static_friction=0.4, pad_kinetic_friction=0.3)
    assert grips_less.drag_force_threshold(1.0) == float("inf")
    with pytest.raises(ValueError, match="panel_weight_n"):
        material.drag_force_threshold(-1.0)


def test_materials_load_from_yaml_with_clear_errors(tmp_path):
    good = tmp_path / "denim.yaml"
    good.write_text("thickness_m: 0.0004\nareal_density_kg_m2: 0.2\nyoungs_modulus_pa: 2.0e7\n")
    material = load_material(good)  # YAML 1.1 reads 2.0e7 as text; it is still a number
    assert material.name == "denim" and material.youngs_modulus_pa == 2.0e7
    worded = tmp_path / "worded.yaml"
    worded.write_text("thickness_m: thin\n")
    with pytest.raises(ValueError, match="thickness_m must be a number, got 'thin'"):
        load_material(worded)
    unknown = tmp_path / "typo.yaml"
    unknown.write_text("thicknes_m: 0.0004\n")
    with pytest.raises(ValueError, match=r"unknown fields \['thicknes_m'\]"):
        load_material(unknown)
    listed = tmp_path / "list.yml"
    listed.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="must hold a mapping"):
        load_material(listed)
    invalid = tmp_path / "bad.yaml"
    invalid.write_text("poisson_ratio: 0.7\n")
    with pytest.raises(ValueError, match=r"bad.yaml: poisson_ratio"):
        load_material(invalid)
    with pytest.raises(FileNotFoundError):
        load_material(tmp_path / "missing.yaml")
    with pytest.raises(ValueError, match="unknown material 'silk'"):
        load_material("silk")
