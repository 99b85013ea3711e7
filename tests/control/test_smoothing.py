import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.smoothing import ArmSmoother, SmootherConfig, SmoothingError

CONFIG = SmootherConfig()
DT = 1.0 / CONFIG.low_level_rate_hz


def assert_within_limits(samples, start, config=CONFIG):
    velocity = np.vstack([start, samples])
    acceleration = np.diff(velocity, axis=0) / DT
    jerk = np.diff(acceleration, axis=0) / DT
    assert np.all(np.isfinite(samples))
    assert np.all(np.abs(velocity) <= config.velocity_limits * (1 + 1e-9))
    assert np.all(np.abs(acceleration) <= config.acceleration_limits * (1 + 1e-6))
    assert np.all(np.abs(jerk) <= config.jerk_limits * (1 + 1e-6))


def run(smoother, targets):
    return np.vstack([smoother.smooth(target) for target in targets])


twist = st.tuples(
    st.floats(-CONFIG.max_linear_speed, CONFIG.max_linear_speed),
    st.floats(-CONFIG.max_linear_speed, CONFIG.max_linear_speed),
    st.floats(-CONFIG.max_angular_speed, CONFIG.max_angular_speed),
)


@settings(max_examples=40, derandomize=True, deadline=None)
@given(targets=st.lists(twist, min_size=1, max_size=8))
def test_smoothed_profiles_respect_velocity_acceleration_and_jerk_limits(targets):
    smoother = ArmSmoother(CONFIG)
    samples = run(smoother, targets)
    assert samples.shape == (CONFIG.samples_per_tick * len(targets), 3)
    assert_within_limits(samples, np.zeros(3))


def test_samples_per_tick_follow_the_rates():
    assert CONFIG.samples_per_tick == 25
    assert ArmSmoother(SmootherConfig(low_level_rate_hz=1000.0)).smooth(np.zeros(3)).shape == (
        50,
        3,
    )


def test_constant_target_is_reached_and_held():
    smoother = ArmSmoother(CONFIG)
    target = np.array([0.05, -0.03, 0.2])
    samples = run(smoother, [target] * 10)
    np.testing.assert_allclose(samples[-50:], np.tile(target, (50, 1)), atol=1e-12)
    np.testing.assert_allclose(smoother.velocity, target, atol=1e-12)
    np.testing.assert_allclose(smoother.acceleration, 0.0, atol=1e-12)


def test_stop_decelerates_within_the_jerk_limit_and_comes_to_rest():
    smoother = ArmSmoother(CONFIG)
    cruise = CONFIG.velocity_limits * np.array([1.0, -1.0, 1.0])
    run(smoother, [cruise] * 10)
    start = smoother.velocity
    stop = run(smoother, [np.zeros(3)] * 8)
    assert_within_limits(stop, start)
    # Time-optimal braking from cruise takes v/a + a/j per axis.
    braking = np.max(
        CONFIG.velocity_limits / CONFIG.acceleration_limits
        + CONFIG.acceleration_limits / CONFIG.jerk_limits
    )
    at_rest = int(np.ceil(braking / DT)) + 1
    np.testing.assert_allclose(stop[at_rest:], 0.0, atol=1e-12)
    assert np.abs(stop[: at_rest - 2]).max() > 0  # it does not stop instantaneously


def test_reset_restarts_from_the_given_velocity():
    smoother = ArmSmoother(CONFIG)
    smoother.reset([0.02, 0.0, 0.1])
    samples = smoother.smooth([0.02, 0.0, 0.1])
    np.testing.assert_allclose(samples, np.tile([0.02, 0.0, 0.1], (25, 1)), atol=1e-12)


def test_targets_beyond_the_velocity_limits_are_refused():
    smoother = ArmSmoother(CONFIG)
    with pytest.raises(ValueError, match="exceeds the velocity limits"):
        smoother.smooth([CONFIG.max_linear_speed * 1.5, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        smoother.smooth([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="start velocity"):
        smoother.reset([0.0, 0.0, 2 * CONFIG.max_angular_speed])


def test_ruckig_failure_is_surfaced():
    smoother = ArmSmoother(SmootherConfig(max_linear_jerk=1e-300))
    with pytest.raises(SmoothingError, match="ruckig"):
        smoother.smooth([0.05, 0.0, 0.0])


@pytest.mark.parametrize(
    ("field", "value"),
    [("max_linear_jerk", 0.0), ("max_angular_speed", -1.0), ("control_rate_hz", float("nan"))],
)
def test_config_names_the_broken_constraint(field, value):
    with pytest.raises(ValueError, match=field):
        SmootherConfig(**{field: value})


def test_config_requires_an_integer_rate_ratio():
    with pytest.raises(ValueError, match="integer multiple"):
        SmootherConfig(low_level_rate_hz=500.0, control_rate_hz=30.0)
