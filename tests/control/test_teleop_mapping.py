import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.controller import ControllerConfig, DualArmController
from control.safety_filter import SafetyFilterConfig
from control.teleop import OperatorPolicy, TeleopMapping, TeleopMappingConfig, shape_axis
from hardware.interfaces import ArmState, DualArmCommand, DualArmState
from hardware.teleop.device import PadInput, TeleopReading


def reading(left=None, right=None, analog=False, fault=""):
    return TeleopReading(left or PadInput(), right or PadInput(), analog=analog, fault=fault)


def test_the_dead_zone_swallows_small_deflections_and_the_expo_curve_keeps_the_ends():
    assert shape_axis(0.05, 0.1, 0.5) == 0.0 and shape_axis(-0.1, 0.1, 0.5) == 0.0
    assert shape_axis(1.0, 0.1, 0.5) == 1.0 and shape_axis(-1.0, 0.1, 0.5) == -1.0
    half = (0.55 - 0.1) / 0.9  # half-way through the live range
    assert shape_axis(0.55, 0.1, 0.0) == pytest.approx(half)
    assert shape_axis(0.55, 0.1, 1.0) == pytest.approx(half**3)  # finer near the centre
    assert shape_axis(-0.55, 0.1, 0.5) == pytest.approx(-(0.5 * half + 0.5 * half**3))
    assert shape_axis(3.0, 0.1, 0.5) == 1.0


def test_keys_are_used_as_they_are_and_scaled_to_the_limits():
    mapping = TeleopMapping(TeleopMappingConfig(max_linear_speed=0.08, max_angular_speed=0.4))
    command = mapping.command(
        reading(PadInput((0.5, -1.0, 1.0), 0.4, True), PadInput((0.0, 0.0, -0.5), 1.0, True))
    )
    np.testing.assert_allclose(command.left.as_vector(), [0.04, -0.08, 0.4, 4.0])
    np.testing.assert_allclose(command.right.as_vector(), [0.0, 0.0, -0.2, 10.0])


def test_analog_axes_pass_the_dead_zone_and_expo():
    config = TeleopMappingConfig(dead_zone=0.2, expo=0.0)
    analog = reading(PadInput((0.1, 0.6, 0.0), 0.1, True), analog=True)
    command = TeleopMapping(config).command(analog)
    assert command.left.vx == 0.0 and command.left.fz == 0.0
    assert command.left.vy == pytest.approx(0.1 * 0.5)


@pytest.mark.parametrize(("release", "fz"), [("hold", 4.0), ("lift", 0.0)])
def test_without_the_deadman_the_pads_stop_and_hold_or_lift(release, fz):
    mapping = TeleopMapping(TeleopMappingConfig(release=release))
    pressing = mapping.command(reading(PadInput((1.0, 1.0, 1.0), 0.4, True)))
    assert pressing.left.fz == pytest.approx(4.0)
    for _ in range(3):  # the deadman let go, the device still deflected
        released = mapping.command(reading(PadInput((1.0, 1.0, 1.0), 1.0, False)))
        assert (released.left.vx, released.left.vy, released.left.wz) == (0.0, 0.0, 0.0)
        assert released.left.fz == pytest.approx(fz)
    mapping.reset()
    assert mapping.command(reading()).left.fz == 0.0


def test_a_faulty_device_stops_the_pads():
    mapping = TeleopMapping(TeleopMappingConfig(release="lift"))
    mapping.command(reading(PadInput((1.0, 0.0, 0.0), 0.5, True)))
    command = mapping.command(reading(PadInput((1.0, 0.0, 0.0), 0.5, True), fault="lost"))
    assert command.left.as_vector().tolist() == [0.0, 0.0, 0.0, 0.0]


def test_the_operator_frame_turns_into_the_table_frame():
    mapping = TeleopMapping(TeleopMappingConfig(frame_yaw_deg=90.0))
    command = mapping.command(reading(PadInput((0.0, 1.0, 0.0), 0.0, True)))
    assert command.left.vx == pytest.approx(-0.1) and command.left.vy == pytest.approx(
        0.0, abs=1e-12
    )


@settings(max_examples=60, derandomize=True, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
            st.lists(st.floats(0.0, 1.0), min_size=2, max_size=2),
            st.lists(st.booleans(), min_size=2, max_size=2),
            st.booleans(),
        ),
        min_size=1,
        max_size=20,
    ),
    st.floats(0.0, 360.0),
)
def test_commands_keep_the_limits_under_random_input(inputs, yaw):
    config = TeleopMappingConfig(max_linear_speed=0.07, max_angular_speed=0.3, frame_yaw_deg=yaw)
    mapping = TeleopMapping(config)
    for axes, press, enabled, analog in inputs:
        pads = [PadInput(tuple(axes[3 * k : 3 * k + 3]), press[k], enabled[k]) for k in range(2)]
        command = mapping.command(TeleopReading(*pads, analog=analog))
        for arm in (command.left, command.right):
            values = arm.as_vector()
            assert np.all(np.isfinite(values))
            assert abs(arm.vx) <= 0.07 + 1e-12 and abs(arm.vy) <= 0.07 + 1e-12
            assert abs(arm.wz) <= 0.3 + 1e-12 and 0.0 <= arm.fz <= config.max_force_n
        for arm, pad in zip((command.left, command.right), pads, strict=True):
            if not pad.enabled:
                assert (arm.vx, arm.vy, arm.wz) == (0.0, 0.0, 0.0)


@settings(max_examples=15, derandomize=True, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
            st.lists(st.floats(0.0, 1.0), min_size=2, max_size=2),
        ),
        min_size=1,
        max_size=10,
    )
)
def test_the_safety_filter_stands_between_the_operator_and_the_arms(inputs):
    controller_config = ControllerConfig()
    safety = controller_config.safety
    controller = DualArmController(controller_config)
    mapping = TeleopMapping()
    pads = [np.array([-0.05, 0.0]), np.array([0.05, 0.0])]  # closer than the 0.12 m minimum
    for axes, press in inputs:
        operator = [PadInput(tuple(axes[3 * k : 3 * k + 3]), press[k], True) for k in range(2)]
        requested = mapping.command(TeleopReading(*operator, analog=True))
        state = DualArmState(*(ArmState([*p, 0.0]) for p in pads))
        safe = controller.step(requested, state).command
        for arm in (safe.left, safe.right):
            assert np.all(np.isfinite(arm.as_vector())) and np.all(np.isfinite(arm.profile))
            assert abs(arm.vx) <= safety.max_linear_speed + 1e-9
            assert abs(arm.wz) <= safety.max_angular_speed + 1e-9
            assert arm.fz <= safety.max_force
        gap = pads[1] - pads[0]
        closing = np.dot([safe.right.vx - safe.left.vx, safe.right.vy - safe.left.vy], gap)
        assert closing >= -1e-9  # below the minimum distance the pads may only part


def test_mapping_limits_above_the_safety_filter_are_refused():
    TeleopMappingConfig().check_within(SafetyFilterConfig())
    with pytest.raises(ValueError, match=r"max_force_n \(20.0\) must not exceed .* \(15.0\)"):
        TeleopMappingConfig(max_force_n=20.0).check_within(SafetyFilterConfig())


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"max_linear_speed": 0.0}, "max_linear_speed must be finite and > 0"),
        ({"max_force_n": math.inf}, "max_force_n must be finite and > 0"),
        ({"dead_zone": 1.0}, r"dead_zone must lie in \[0, 1\)"),
        ({"expo": -0.1}, r"expo must lie in \[0, 1\]"),
        ({"release": "drop"}, "release must be one of"),
    ],
)
def test_bad_mapping_settings_are_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        TeleopMappingConfig(**changes)


def test_the_operator_policy_acts_with_the_last_offered_command():
    policy = OperatorPolicy()
    assert policy.act(None) == DualArmCommand()
    command = TeleopMapping().command(reading(PadInput((1.0, 0.0, 0.0), 0.4, True)))
    policy.offer(command)
    policy.reset()
    assert policy.act(None) is command
