import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.controller import ControllerConfig, DualArmController
from control.safety_filter import SafetyFilterConfig
from control.smoothing import SmootherConfig
from control.visual_servo import VisualServo
from hardware.interfaces import ArmCommand, ArmState, DualArmCommand, DualArmState
from perception.metrics import place_mesh, planar_pose_error
from perception.template import default_template

CONFIG = ControllerConfig()
DT = 1.0 / CONFIG.smoother.low_level_rate_hz


def dual_state(pads, fz=(0.0, 0.0)):
    return DualArmState(
        ArmState([*pads[0], 0.0], force=[0.0, 0.0, fz[0]]),
        ArmState([*pads[1], 0.0], force=[0.0, 0.0, fz[1]]),
    )


def request(values, fz=4.0):
    return DualArmCommand(ArmCommand(*values[:3], fz=fz), ArmCommand(*values[3:], fz=fz))


def run_profiles(controller, requests, pads, fz=(0.0, 0.0)):
    """Tick the controller, moving the pads along the returned profiles; return all samples."""
    samples = []
    for values in requests:
        step = controller.step(request(values), dual_state(pads, fz))
        profiles = [step.command.left.profile, step.command.right.profile]
        for arm in range(2):
            pads[arm] = pads[arm] + DT * profiles[arm][:, :2].sum(axis=0)
        samples.append(np.hstack(profiles))
    return np.vstack(samples)


@settings(max_examples=20, derandomize=True, deadline=None)
@given(st.lists(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6), min_size=1, max_size=12))
def test_profiles_respect_filter_and_smoother_limits(scaled_requests):
    controller = DualArmController(CONFIG)
    limits = CONFIG.safety.speed_limits
    requests = [np.asarray(r) * limits for r in scaled_requests] + [np.zeros(6)] * 3
    pads = [np.array([-0.2, 0.0]), np.array([0.2, 0.05])]
    samples = run_profiles(controller, requests, pads)
    assert samples.shape == (len(requests) * CONFIG.smoother.samples_per_tick, 6)
    assert np.all(np.isfinite(samples))
    velocity = np.vstack([np.zeros(6), samples])
    acceleration = np.diff(velocity, axis=0) / DT
    jerk = np.diff(acceleration, axis=0) / DT
    smoother = CONFIG.smoother
    assert np.all(np.abs(velocity) <= limits * (1 + 1e-9))
    assert np.all(np.abs(acceleration) <= np.tile(smoother.acceleration_limits, 2) * (1 + 1e-6))
    assert np.all(np.abs(jerk) <= np.tile(smoother.jerk_limits, 2) * (1 + 1e-6))


def test_step_attaches_profiles_to_the_filtered_command():
    controller = DualArmController()
    step = controller.step(
        request([0.3, 0.0, 0.0, 0.0, 0.0, 0.0], fz=40.0), dual_state([(-0.2, 0), (0.2, 0)])
    )
    assert step.safety.feasible and step.safety.modified
    left = step.command.left
    assert left.vx == pytest.approx(CONFIG.safety.step_limits[0])  # acceleration-limited
    assert left.fz == CONFIG.safety.max_force
    assert left.profile.shape == (CONFIG.smoother.samples_per_tick, 3)
    assert step.command.right.profile.shape == (CONFIG.smoother.samples_per_tick, 3)
    assert 0 < left.profile[-1, 0] <= left.vx


def test_safe_stop_decelerates_smoothly_and_reports_why():
    controller = DualArmController()
    pads = [np.array([-0.2, 0.0]), np.array([0.2, 0.0])]
    run_profiles(controller, [[0.1, 0, 0, 0.1, 0, 0]] * 8, pads)
    moving = controller.smoothers[1].velocity[0]
    assert moving > 0.05
    # The right pad is pushed past the workspace edge while moving outwards.
    edge = CONFIG.safety.workspace.x_max + 0.02
    step = controller.step(request([0.1, 0, 0, 0.1, 0, 0]), dual_state([pads[0], (edge, 0.0)]))
    assert not step.safety.feasible and "right v_x" in step.safety.reason
    assert step.command.right.vx == 0.0
    profile = step.command.right.profile[:, 0]
    assert profile[0] > 0 and profile[-1] < moving  # braking within the jerk limit, not a jump


def test_reset_brings_smoothers_and_filter_to_rest():
    controller = DualArmController()
    run_profiles(
        controller, [[0.1, 0, 0, 0.1, 0, 0]] * 4, [np.array([-0.2, 0.0]), np.array([0.2, 0.0])]
    )
    controller.reset()
    np.testing.assert_array_equal(controller.safety_filter.previous, 0.0)
    for smoother in controller.smoothers:
        np.testing.assert_array_equal(smoother.velocity, 0.0)


def test_config_checks_rates_and_speed_limits_agree():
    with pytest.raises(ValueError, match="control_rate_hz"):
        ControllerConfig(smoother=SmootherConfig(control_rate_hz=10.0))
    with pytest.raises(ValueError, match="max_linear_speed"):
        ControllerConfig(safety=SafetyFilterConfig(max_linear_speed=0.2))
    with pytest.raises(ValueError, match="max_angular_speed"):
        ControllerConfig(smoother=SmootherConfig(max_angular_speed=0.1))
    with pytest.raises(ValueError, match="reaction_time"):
        ControllerConfig(smoother=SmootherConfig(max_linear_jerk=1.0))


def test_at_rate_moves_the_filter_and_the_smoothers_to_one_new_rate():
    default = ControllerConfig()
    config = default.at_rate(25.0)
    assert config.safety.control_period == pytest.approx(0.04)
    assert config.smoother.control_rate_hz == 25.0
    assert config.safety.max_linear_speed == default.safety.max_linear_speed
    assert config.smoother.max_linear_jerk == default.smoother.max_linear_jerk
    assert default.safety.control_period == 0.05  # the original is unchanged
    assert DualArmController(config).config == config


def test_visual_servo_through_the_controller_aligns_a_rigid_panel():
    template = default_template()
    target = place_mesh(template.vertices, 0.0, 0.0, 0.1)
    current = place_mesh(template.vertices, 0.03, -0.02, 0.1 + np.radians(15.0))
    grasp_ids = [template.keypoints["left_hem_corner"], template.keypoints["right_shoulder"]]
    servo, controller = VisualServo(), DualArmController()
    for _ in range(200):
        error = planar_pose_error(current, target)
        if error.translation_norm < 1e-3 and abs(error.theta) < np.radians(0.1):
            break
        grasps = current[grasp_ids, :2]
        vs = servo.command(current, target, grasps)
        step = controller.step(vs.command, dual_state(grasps, (4.0, 4.0)))
        assert step.safety.feasible
        # The panel is glued to the pads: rotate it with the pads' yaw and move it with the
        # centroid of the two pads.
        profiles = np.stack([step.command.left.profile, step.command.right.profile])
        displacement = DT * profiles.sum(axis=1)
        rotation = displacement[:, 2].mean()
        pivot = grasps.mean(axis=0)
        c, s = np.cos(rotation), np.sin(rotation)
        xy = (
            (current[:, :2] - pivot) @ np.array([[c, s], [-s, c]])
            + pivot
            + displacement[:, :2].mean(axis=0)
        )
        current = np.column_stack([xy, current[:, 2]])
    else:
        pytest.fail(f"no convergence through the controller: {error}")


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_pads_following_the_profiles_stay_in_the_workspace_and_apart(seed):
    rng = np.random.default_rng(seed)
    controller = DualArmController()
    safety = CONFIG.safety
    workspace = safety.workspace
    pads = [np.array([-0.2, 0.0]), np.array([0.2, 0.1])]
    closest, outside, stops = np.inf, 0.0, 0
    for tick in range(1500):
        values = rng.uniform(-3.0, 3.0, 6) * safety.speed_limits
        if tick % 50 < 25:  # long pushes towards the edges and towards each other
            values[[0, 3]] = np.sign(values[[0, 3]]) * 3 * safety.max_linear_speed
        step = controller.step(request(values), dual_state(pads))
        stops += not step.safety.feasible
        paths = [
            pads[arm] + DT * np.cumsum(profile[:, :2], axis=0)
            for arm, profile in enumerate([step.command.left.profile, step.command.right.profile])
        ]
        for path in paths:
            outside = max(outside, np.max(workspace.lower - path), np.max(path - workspace.upper))
        closest = min(closest, np.linalg.norm(paths[1] - paths[0], axis=1).min())
        pads = [path[-1] for path in paths]
    assert stops == 0
    assert outside <= 1e-9
    assert closest >= safety.min_pad_distance - 0.002
