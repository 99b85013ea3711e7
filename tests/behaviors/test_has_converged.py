import math

import pytest
from behavior_fakes import estimate, tick, writer
from py_trees.common import Status

from behaviors import keys
from behaviors.conditions.has_converged import ConvergenceMonitor, HasConverged
from behaviors.config import ConvergenceConfig, Hysteresis

S, F = Status.SUCCESS, Status.FAILURE
DEG = math.radians(1.0)


def config(**overrides) -> ConvergenceConfig:
    values = dict(hold_estimates=3, stall_estimates=4, stall_error_m=0.008, min_progress_m=0.0005)
    values.update(overrides)
    return ConvergenceConfig(**values)


def test_tolerance_held_for_k_estimates_then_left_past_the_leave_tolerance():
    bb = writer()
    guard = HasConverged(config(stall_estimates=50))  # 5 mm / 0.5° on, 8 mm / 0.8° off, K = 3
    script = [
        (0.020, 0.0, F),
        (0.004, 0.0, F),  # 1 estimate within
        (0.004, 0.0, F),  # 2
        (0.006, 0.0, F),  # out of the enter tolerance: count restarts
        (0.004, 0.0, F),
        (0.003, 0.2 * DEG, F),
        (0.003, -0.4 * DEG, S),  # 3 estimates within: converged
        (0.007, 0.7 * DEG, S),  # inside the leave tolerances: stays converged
        (0.007, 0.9 * DEG, F),  # |θ| past 0.8°: not converged
        (0.004, 0.0, F),  # has to hold K estimates again
        (0.004, 0.0, F),
        (0.004, 0.0, S),
        (0.0081, 0.0, F),  # ‖ē‖ past 8 mm
    ]
    for time, (error, theta, expected) in enumerate(script):
        keys.write(bb, keys.ESTIMATE, estimate(error=error, theta=theta, timestamp=time))
        tick(guard, bb)
        assert guard.status == expected, (error, theta, guard.feedback_message)


def test_a_repeated_estimate_is_no_new_evidence():
    bb = writer()
    guard = HasConverged(config())  # K = 3
    keys.write(bb, keys.ESTIMATE, estimate(error=0.004, timestamp=0.0))
    for _ in range(5):  # five ticks, one estimate
        tick(guard, bb)
    assert guard.status == F
    for time in (0.1, 0.2):
        keys.write(bb, keys.ESTIMATE, estimate(error=0.004, timestamp=time))
        tick(guard, bb)
    assert guard.status == S  # the third distinct estimate within tolerance


def test_a_tick_without_the_guard_starts_the_count_again():
    bb = writer()
    guard = HasConverged(config())  # K = 3
    for time in (0.0, 0.1):
        keys.write(bb, keys.ESTIMATE, estimate(error=0.004, timestamp=time))
        tick(guard, bb)
    keys.write(bb, keys.TICK, keys.read(bb, keys.TICK) + 1)  # a tick that skips the guard
    for time, expected in ((0.2, F), (0.3, F), (0.4, S)):
        keys.write(bb, keys.ESTIMATE, estimate(error=0.004, timestamp=time))
        tick(guard, bb)
        assert guard.status == expected


def test_no_further_progress_inside_the_stall_tolerance_counts_as_converged():
    monitor = ConvergenceMonitor(config(hold_estimates=100))
    stalled = [0.0070, 0.0069, 0.0068, 0.0067]  # 0.3 mm over 4 estimates: less than 0.5 mm
    assert [monitor.update(e, 0.0) for e in stalled] == [False, False, False, True]
    assert "no progress" in monitor.reason


def test_a_panel_nobody_servos_does_not_stall_into_convergence():
    monitor = ConvergenceMonitor(config(hold_estimates=100))
    waiting = [0.0070, 0.0069, 0.0068, 0.0067, 0.0067]  # a handoff's pads on their way
    assert not any(monitor.update(e, 0.0, servoing=False) for e in waiting)
    stalled = [0.0067, 0.0066, 0.0066, 0.0066]  # servoing again: the window starts afresh
    assert [monitor.update(e, 0.0, servoing=True) for e in stalled] == [False, False, False, True]


def test_the_guard_counts_a_stall_only_after_servo_ticks():
    bb = writer()
    guard = HasConverged(config(hold_estimates=100))
    script = [("handoff", F)] * 6 + [("servo", F)] * 3 + [("servo", S)]  # stall window: 4
    for time, (phase, expected) in enumerate(script):
        keys.write(bb, keys.PHASE, phase)
        keys.write(bb, keys.ESTIMATE, estimate(error=0.007, timestamp=time))
        tick(guard, bb)
        assert guard.status == expected, phase


def test_progress_or_a_large_error_is_not_a_stall():
    monitor = ConvergenceMonitor(config(hold_estimates=100))
    improving = [0.0079, 0.0076, 0.0073, 0.0070, 0.0067]  # 1.2 mm over the window
    assert not any(monitor.update(e, 0.0) for e in improving)
    far = ConvergenceMonitor(config(hold_estimates=100))
    assert not any(far.update(0.03, 0.0) for _ in range(10))  # stuck, but 3 cm off


def test_non_finite_errors_reset_convergence():
    monitor = ConvergenceMonitor(config(hold_estimates=1))
    assert monitor.update(0.001, 0.0)
    assert not monitor.update(math.nan, 0.0)
    assert monitor.update(0.001, 0.0)


def test_config_rejects_a_stall_tolerance_past_the_leave_tolerance():
    with pytest.raises(ValueError, match="stall_error_m"):
        ConvergenceConfig(error_m=Hysteresis(0.005, 0.008, above=False), stall_error_m=0.01)
    with pytest.raises(ValueError, match="hold_estimates"):
        ConvergenceConfig(hold_estimates=0)
