import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.safety_filter import (
    Rectangle,
    SafetyFilter,
    SafetyFilterConfig,
    braking_speed,
)
from hardware.interfaces import ArmCommand, ArmState, DualArmCommand, DualArmState

CONFIG = SafetyFilterConfig()
DT = CONFIG.control_period
TOL = 1e-7


def state(left_xy, right_xy, left_fz=0.0, right_fz=0.0):
    return DualArmState(
        ArmState([*left_xy, 0.0], force=[0.0, 0.0, left_fz]),
        ArmState([*right_xy, 0.0], force=[0.0, 0.0, right_fz]),
    )


def command(twists, forces=(4.0, 4.0)):
    twists = np.asarray(twists, dtype=float)
    return DualArmCommand(
        ArmCommand(*twists[:3], fz=forces[0]), ArmCommand(*twists[3:], fz=forces[1])
    )


def twists_of(result):
    return result.command.as_vector()[[0, 1, 2, 4, 5, 6]]


def pads_of(arm_state):
    return np.array([arm_state.left.position[:2], arm_state.right.position[:2]])


def assert_respects_limits(result, requested, arm_state, previous, grasp_reference, config=CONFIG):
    """Check a filtered command against every limit, from the limits' definitions."""
    forces = result.command.as_vector()[[3, 7]]
    np.testing.assert_allclose(
        forces, np.clip([requested.left.fz, requested.right.fz], 0, config.max_force)
    )
    u = twists_of(result)
    assert np.all(np.isfinite(u))
    if not result.feasible:
        assert result.reason.startswith("safe stop")
        np.testing.assert_array_equal(u, 0.0)
        return
    assert np.all(np.abs(u) <= config.speed_limits + TOL)
    assert np.all(np.abs(u - previous) <= config.step_limits + TOL)
    workspace = config.workspace
    pads = pads_of(arm_state)
    for arm in range(2):
        pad, velocity = pads[arm], u[3 * arm : 3 * arm + 2]
        after = pad + DT * velocity
        for axis in range(2):
            lo, hi = workspace.lower[axis], workspace.upper[axis]
            if pad[axis] > hi:
                assert velocity[axis] <= TOL
            elif pad[axis] < lo:
                assert velocity[axis] >= -TOL
            else:
                assert lo - TOL <= after[axis] <= hi + TOL
    offset = pads[1] - pads[0]
    distance = np.linalg.norm(offset)
    rate = np.dot(offset / distance, u[3:5] - u[0:2])
    closest, farthest = config.min_pad_distance, np.inf
    if grasp_reference is not None:
        closest = max(closest, grasp_reference - config.max_grasp_compression)
        farthest = grasp_reference + config.max_grasp_stretch
    if distance < closest:
        assert rate >= -TOL
    else:
        assert distance + DT * rate >= closest - TOL
        # The linear prediction bounds the true distance from below.
        assert np.linalg.norm(offset + DT * (u[3:5] - u[0:2])) >= closest - TOL
    if distance > farthest:
        assert rate <= TOL
    else:
        assert distance + DT * rate <= farthest + TOL


xy = st.tuples(st.floats(-0.6, 0.6), st.floats(-0.5, 0.5))
speeds = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).map(
    lambda v: np.asarray(v) * CONFIG.speed_limits
)
requests = st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6).map(
    lambda v: np.asarray(v) * CONFIG.speed_limits
)
forces = st.tuples(st.floats(0.0, 30.0), st.floats(0.0, 30.0))
grasp = st.sampled_from([(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (4.0, 4.0)])


@settings(max_examples=150, derandomize=True, deadline=None)
@given(
    left=xy,
    separation=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.3, 0.3)),
    drift=st.tuples(st.floats(-0.03, 0.03), st.floats(-0.03, 0.03)),
    previous=speeds,
    request=requests,
    request_forces=forces,
    measured=grasp,
)
def test_filtered_command_respects_every_limit(
    left, separation, drift, previous, request, request_forces, measured
):
    right = np.add(left, separation)
    if np.linalg.norm(separation) < 1e-3:
        right = right + np.array([0.05, 0.0])
    safety = SafetyFilter(CONFIG)
    safety.reset(command(previous))
    onset = state(left, right, *measured)
    first = safety.filter(command(request, request_forces), onset)
    assert_respects_limits(
        first, command(request, request_forces), onset, previous, safety.grasp_reference
    )
    # A second tick after the pads drifted: the grasp band now refers to the onset distance.
    moved = state(left, right + np.asarray(drift), *measured)
    reference = safety.grasp_reference
    assert (reference is not None) == (min(measured) >= CONFIG.grasp_force)
    previous_output = safety.previous
    second = safety.filter(command(-request, request_forces), moved)
    assert_respects_limits(
        second, command(-request, request_forces), moved, previous_output, reference
    )


@settings(max_examples=30, derandomize=True, deadline=None)
@given(
    left=st.tuples(st.floats(-0.3, -0.1), st.floats(-0.2, 0.2)),
    right=st.tuples(st.floats(0.1, 0.3), st.floats(-0.2, 0.2)),
    request=requests,
    previous=speeds,
)
def test_solution_is_the_same_with_another_qp_solver(left, right, request, previous):
    results = []
    for solver in ("daqp", "qpoases"):
        safety = SafetyFilter(SafetyFilterConfig(solver=solver))
        safety.reset(command(previous))
        results.append(safety.filter(command(request), state(left, right, 4.0, 4.0)))
    assert results[0].feasible == results[1].feasible
    np.testing.assert_allclose(twists_of(results[0]), twists_of(results[1]), atol=1e-6)


def test_request_within_limits_passes_unchanged():
    safety = SafetyFilter()
    request = command([0.02, -0.01, 0.1, 0.02, -0.01, 0.1])
    result = safety.filter(request, state((-0.2, 0.0), (0.2, 0.0)))
    assert result.feasible and not result.modified
    assert result.reason == "request within limits"
    np.testing.assert_allclose(result.command.as_vector(), request.as_vector(), atol=1e-9)
    assert result.solve_time_s > 0


def test_acceleration_limit_ramps_a_large_request():
    safety = SafetyFilter()
    request = command([0.1, 0.0, 0.0, 0.1, 0.0, 0.0])
    first = safety.filter(request, state((-0.2, 0.0), (0.2, 0.0)))
    assert first.modified
    np.testing.assert_allclose(twists_of(first)[[0, 3]], CONFIG.step_limits[0])


def test_pad_at_the_workspace_edge_cannot_move_out():
    safety = SafetyFilter()
    edge = CONFIG.workspace.x_max
    safety.reset(command([0.0, 0.0, 0.0, 0.02, 0.0, 0.0]))
    result = safety.filter(command([0.0, 0.0, 0.0, 0.02, 0.0, 0.0]), state((0.0, 0.0), (edge, 0.0)))
    assert result.feasible
    assert twists_of(result)[3] <= 1e-9


def test_pads_may_not_close_below_the_minimum_distance():
    safety = SafetyFilter()
    gap = CONFIG.min_pad_distance + 0.001
    safety.reset(command([0.02, 0.0, 0.0, -0.02, 0.0, 0.0]))
    result = safety.filter(
        command([0.02, 0.0, 0.0, -0.02, 0.0, 0.0]), state((-gap / 2, 0.0), (gap / 2, 0.0))
    )
    u = twists_of(result)
    assert result.feasible and result.modified
    assert gap + DT * (u[3] - u[0]) >= CONFIG.min_pad_distance - 1e-9


def test_grasped_pads_neither_stretch_nor_buckle_the_fabric():
    safety = SafetyFilter()
    grasped = state((-0.2, 0.0), (0.2, 0.0), 4.0, 4.0)
    apart = command([-0.02, 0.0, 0.0, 0.02, 0.0, 0.0])
    distances = [0.4]
    for _ in range(20):
        result = safety.filter(apart, grasped)
        u = twists_of(result)
        left, right = pads_of(grasped) + DT * u.reshape(2, 3)[:, :2]
        grasped = state(left, right, 4.0, 4.0)
        distances.append(np.linalg.norm(right - left))
    assert safety.grasp_reference == pytest.approx(0.4)
    assert max(distances) <= 0.4 + CONFIG.max_grasp_stretch + 1e-9
    assert max(distances) >= 0.4 + 0.9 * CONFIG.max_grasp_stretch  # it does stretch up to the band
    # The same request is not limited once the pads stop grasping.
    free = safety.filter(apart, state(left, right, 4.0, 0.0))
    assert safety.grasp_reference is None
    assert not free.modified


def test_contradicting_bounds_give_a_safe_stop_with_the_reason():
    safety = SafetyFilter()
    # Moving out of the workspace at full speed, already past its edge: braking in one tick is
    # beyond the acceleration limit.
    fast = command([0.0, 0.0, 0.0, 0.1, 0.0, 0.0], forces=(3.0, 40.0))
    safety.reset(fast)
    result = safety.filter(fast, state((0.0, 0.0), (CONFIG.workspace.x_max + 0.01, 0.0)))
    assert not result.feasible
    assert result.reason == "safe stop: bounds on right v_x contradict each other"
    np.testing.assert_array_equal(
        result.command.as_vector(), [0, 0, 0, 3.0, 0, 0, 0, CONFIG.max_force]
    )
    # The stop restarts the acceleration limit from rest, so the next tick is feasible again.
    again = safety.filter(fast, state((0.0, 0.0), (CONFIG.workspace.x_max + 0.01, 0.0)))
    assert again.feasible


def test_infeasible_distance_row_gives_a_safe_stop():
    safety = SafetyFilter()
    # Pads closer than the minimum and closing fast: they cannot stop approaching in one tick.
    closing = command([0.1, 0.0, 0.0, -0.1, 0.0, 0.0])
    safety.reset(closing)
    result = safety.filter(closing, state((-0.03, 0.0), (0.03, 0.0)))
    assert not result.feasible
    assert result.reason.startswith("safe stop: QP failed")


def test_closed_loop_random_requests_keep_pads_safe_without_stops():
    rng = np.random.default_rng(3)
    safety = SafetyFilter()
    left, right = np.array([-0.2, 0.0]), np.array([0.2, 0.1])
    workspace = CONFIG.workspace
    stops = 0
    for _ in range(400):
        request = command(rng.uniform(-3, 3, 6) * CONFIG.speed_limits)
        result = safety.filter(request, state(left, right))
        stops += not result.feasible
        u = twists_of(result)
        left, right = left + DT * u[0:2], right + DT * u[3:5]
        for pad in (left, right):
            assert np.all(pad >= workspace.lower - 1e-9) and np.all(pad <= workspace.upper + 1e-9)
        assert np.linalg.norm(right - left) >= CONFIG.min_pad_distance - 1e-9
    assert stops == 0


def test_braking_speed_stops_within_the_distance():
    a, dt = 0.5, 0.05
    for distance in (0.0, 0.001, 0.01, 0.1):
        v = float(braking_speed(distance, a, dt))
        assert v * dt + v**2 / (2 * a) == pytest.approx(distance, abs=1e-12)
    assert braking_speed(-0.1, a, dt) == 0.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"max_linear_speed": 0.0}, "max_linear_speed"),
        ({"workspace_margin": -0.01}, "workspace_margin"),
        ({"min_pad_distance": 2.0}, "min_pad_distance"),
        ({"solver": "no-such-solver"}, "solver"),
        ({"max_grasp_stretch": float("nan")}, "max_grasp_stretch"),
        ({"reaction_time": 0.01}, "reaction_time"),
    ],
)
def test_config_names_the_broken_constraint(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SafetyFilterConfig(**kwargs)


def test_rectangle_validates_its_bounds():
    with pytest.raises(ValueError, match="x_min < x_max"):
        Rectangle(0.5, 0.4, 0.0, 1.0)
    workspace = SafetyFilterConfig(
        table=Rectangle(-1.0, 1.0, -1.0, 1.0),
        camera_view=Rectangle(-0.5, 2.0, -2.0, 0.6),
        workspace_margin=0.1,
    ).workspace
    assert (workspace.x_min, workspace.x_max, workspace.y_min, workspace.y_max) == pytest.approx(
        (-0.4, 0.9, -0.9, 0.5)
    )


def test_the_visible_table_is_the_table_within_the_camera_view():
    config = SafetyFilterConfig(
        table=Rectangle(-1.0, 1.0, -1.0, 1.0),
        camera_view=Rectangle(-0.5, 2.0, -2.0, 0.6),
        workspace_margin=0.1,
    )
    view = config.visible_table
    assert (view.x_min, view.x_max, view.y_min, view.y_max) == pytest.approx((-0.5, 1.0, -1.0, 0.6))
    np.testing.assert_allclose(config.workspace.lower, view.lower + 0.1)
    np.testing.assert_allclose(config.workspace.upper, view.upper - 0.1)
