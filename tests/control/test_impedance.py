import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.impedance import ImpedanceConfig, ImpedanceController, critical_damping
from hardware.interfaces import PadController

DT = 0.002  # 500 Hz


def press_on_spring(controller, contact_stiffness, desired_fz, z0, steps):
    """Integrate one pad (semi-implicit Euler) above a spring contact at z = 0."""
    mass = controller.config.mass
    z, vz = z0, 0.0
    forces = np.empty(steps)
    for k in range(steps):
        measured = contact_stiffness * max(0.0, -z)
        wrench = controller.wrench(
            [0, 0, z, 0], [0, 0, vz, 0], np.zeros(4), np.zeros(4), measured, desired_fz
        )
        vz += DT * (wrench[2] + measured) / mass
        z += DT * vz
        forces[k] = measured
    return forces


def track_planar(controller, setpoint_pose, setpoint_twist, steps, pose=None):
    config = controller.config
    inertia = np.array([config.mass, config.mass, config.mass, config.yaw_inertia])
    pose = (
        np.array([0.0, 0.0, config.hover_height, 0.0]) if pose is None else np.asarray(pose, float)
    )
    twist = np.zeros(4)
    poses = np.empty((steps, 4))
    for k in range(steps):
        target = setpoint_pose(k * DT)
        wrench = controller.wrench(pose, twist, target, setpoint_twist, 0.0, 0.0)
        twist = twist + DT * wrench / inertia
        pose = pose + DT * twist
        poses[k] = pose
    return poses


def test_implements_pad_controller_protocol():
    assert isinstance(ImpedanceController(), PadController)


def test_default_damping_is_critical():
    config = ImpedanceConfig(stiffness_xy=900.0, mass=2.0)
    assert config.damping_xy == pytest.approx(2.0 * np.sqrt(900.0 * 2.0))
    assert config.damping_yaw == pytest.approx(
        critical_damping(config.stiffness_yaw, config.yaw_inertia)
    )
    assert config.contact_damping == pytest.approx(
        2.0 * np.sqrt((1.0 + config.force_gain) * config.contact_stiffness * config.mass)
    )
    assert ImpedanceConfig(damping_xy=3.0).damping_xy == 3.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("mass", 0.0),
        ("stiffness_xy", -1.0),
        ("force_limit", 0.0),
        ("damping_z", -2.0),
        ("approach_speed", -0.1),
    ],
)
def test_config_names_the_broken_constraint(field, value):
    with pytest.raises(ValueError, match=field):
        ImpedanceConfig(**{field: value})


def test_zero_damping_ratio_without_contact_damping_is_rejected():
    with pytest.raises(ValueError, match="contact_damping"):
        ImpedanceConfig(damping_ratio=0.0)


@settings(max_examples=25, derandomize=True, deadline=None)
@given(
    contact_stiffness=st.floats(1000.0, 20000.0),
    desired_fz=st.floats(0.5, 10.0),
    start_height=st.floats(0.0, 0.05),
)
def test_pressing_settles_to_desired_force_without_exceeding_limit(
    contact_stiffness, desired_fz, start_height
):
    controller = ImpedanceController()
    forces = press_on_spring(controller, contact_stiffness, desired_fz, start_height, steps=2500)
    assert np.all(np.isfinite(forces))
    assert forces.max() <= controller.config.force_limit
    assert forces[-250:] == pytest.approx(desired_fz, rel=0.01)


def test_desired_force_above_limit_is_clipped_to_limit():
    controller = ImpedanceController(ImpedanceConfig(force_limit=6.0))
    forces = press_on_spring(controller, 5000.0, 50.0, 0.0, steps=2000)
    assert forces[-1] == pytest.approx(6.0, rel=1e-3)
    assert forces.max() <= 6.0 + 1e-9


def test_hover_mode_settles_at_hover_height_from_the_table():
    controller = ImpedanceController()
    config = controller.config
    z, vz = 0.0, 0.0
    heights = []
    for _ in range(1500):
        fz = controller.wrench([0, 0, z, 0], [0, 0, vz, 0], np.zeros(4), np.zeros(4), 0.0, 0.0)[2]
        vz += DT * fz / config.mass
        z += DT * vz
        heights.append(z)
    assert heights[-1] == pytest.approx(config.hover_height, abs=1e-4)
    assert max(heights) <= config.hover_height + 1e-6  # critically damped: no overshoot


def test_planar_step_is_tracked_without_overshoot():
    controller = ImpedanceController()
    step = np.array([0.03, -0.02, 0.0, 0.4])
    poses = track_planar(controller, lambda t: step, np.zeros(4), steps=1500)
    assert poses[-1][[0, 1, 3]] == pytest.approx(step[[0, 1, 3]], abs=1e-4)
    assert poses[:, 0].max() <= 0.03 + 1e-6
    assert poses[:, 1].min() >= -0.02 - 1e-6
    assert poses[:, 3].max() <= 0.4 + 1e-6


def test_moving_setpoint_with_feedforward_twist_has_no_steady_lag():
    controller = ImpedanceController()
    velocity = np.array([0.05, 0.02, 0.0, 0.1])
    start = np.array([0.0, 0.0, controller.config.hover_height, 0.0])
    poses = track_planar(controller, lambda t: start + velocity * t, velocity, steps=1500)
    final_target = start + velocity * 1499 * DT
    assert poses[-1][[0, 1, 3]] == pytest.approx(final_target[[0, 1, 3]], abs=2e-4)


def test_yaw_error_wraps_the_short_way():
    controller = ImpedanceController()
    torque = controller.wrench(
        [0, 0, 0.05, np.pi - 0.1], np.zeros(4), [0, 0, 0.05, -np.pi + 0.1], np.zeros(4), 0.0, 0.0
    )[3]
    assert torque > 0  # +0.2 rad the short way, not -6.08 rad


@settings(max_examples=50, derandomize=True, deadline=None)
@given(
    vectors=st.lists(st.floats(-10.0, 10.0), min_size=16, max_size=16),
    measured=st.floats(0.0, 100.0),
    desired=st.floats(0.0, 100.0),
)
def test_wrench_respects_every_limit(vectors, measured, desired):
    controller = ImpedanceController()
    config = controller.config
    pose, twist, sp_pose, sp_twist = np.reshape(vectors, (4, 4))
    wrench = controller.wrench(pose, twist, sp_pose, sp_twist, measured, desired)
    assert np.all(np.isfinite(wrench))
    assert np.hypot(wrench[0], wrench[1]) <= config.planar_force_limit + 1e-9
    assert abs(wrench[2]) <= config.force_limit + 1e-12
    assert abs(wrench[3]) <= config.torque_limit + 1e-12


def test_negative_desired_force_is_rejected():
    with pytest.raises(ValueError, match="desired_fz"):
        ImpedanceController().wrench(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4), 0.0, -1.0)


def test_wrong_shape_is_rejected():
    with pytest.raises(ValueError, match="setpoint_pose"):
        ImpedanceController().wrench(np.zeros(4), np.zeros(4), np.zeros(3), np.zeros(4), 0.0, 1.0)
