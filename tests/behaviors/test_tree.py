import numpy as np
import py_trees
import pytest
from py_trees.common import Status
from tree_harness import (
    COARSE,
    CONFIRM,
    HANDOFF,
    RELEASE,
    SERVO,
    STOP,
    TreeHarness,
    drive_to,
    scripted_config,
)

from behaviors import keys
from behaviors.actions.commanding_leaf import LIFT
from behaviors.config import PlacementConfig
from behaviors.tree import create_root


def test_scripted_episode_coarse_handoff_servo_rewrinkle_and_back_to_done(template):
    h = TreeHarness(template)
    # (ticks, Φ, ‖ē‖ m, θ rad, F_z left, F_z right, pads at home, expected active leaf)
    script = [
        (3, 0.60, 0.200, 0.0, 0.0, 0.0, False, COARSE),  # wrinkled and far: coarse policy
        (1, 0.949, 0.040, 0.0, 0.0, 0.0, False, COARSE),  # not yet flat enough
        (3, 0.96, 0.040, 0.0, 0.0, 0.0, False, HANDOFF),  # flat and aligned: grasp
        (2, 0.96, 0.040, 0.0, 3.0, 2.4, False, HANDOFF),  # only the left pad grasps
        (3, 0.96, 0.030, 0.0, 3.0, 3.0, False, SERVO),  # both grasp: visual servoing
        (2, 0.94, 0.030, 0.0, 3.0, 3.0, False, SERVO),  # Φ dips inside the hysteresis band
        (2, 0.80, 0.030, 0.0, 3.0, 3.0, False, COARSE),  # re-wrinkled: back to coarse
        (2, 0.94, 0.030, 0.0, 0.0, 0.0, False, COARSE),  # recovering, below the enter Φ
        (2, 0.97, 0.030, 0.0, 0.0, 0.0, False, HANDOFF),
        (2, 0.97, 0.020, 0.0, 3.0, 3.0, False, SERVO),
        (2, 0.99, 0.004, 0.001, 3.0, 3.0, False, SERVO),  # within tolerance, K = 3 not yet
        (3, 0.99, 0.004, 0.001, 3.0, 3.0, False, RELEASE),  # converged: release, go home
    ]
    history = []
    for ticks, flatness, error, theta, left, right, home, expected in script:
        h.fabric(flatness, error, theta)
        h.pads(left, right, home)
        for _ in range(ticks):
            active = h.tick()
            history.append(active)
            assert active == expected, (len(history), history)
            assert h.root.status == Status.RUNNING
            phase = {COARSE: "coarse", HANDOFF: "handoff", SERVO: "servo", RELEASE: "done"}
            assert h.read(keys.PHASE) == phase[expected]
    h.pads(0.0, 0.0, at_home=True)
    assert h.tick() == CONFIRM  # pads home, and this tick's estimate confirms the placement
    assert h.root.status == Status.SUCCESS  # the episode is done
    # one controller step per tick, and the coarse policy was restarted on each entry
    assert len(h.controller.requests) == len(history) + 1
    assert h.policy.resets == 2
    assert h.read(keys.FAULT) == ""


def test_the_active_leafs_request_is_what_reaches_the_arms_on_a_phase_switch(template):
    h = TreeHarness(template)
    h.fabric(0.96, 0.03)
    h.pads(3.0, 3.0)
    assert h.tick() == SERVO
    h.fabric(0.5, 0.03)  # re-wrinkle: ServoToTarget is stopped before RunCoarsePolicy runs
    assert h.tick() == COARSE
    np.testing.assert_array_equal(h.arms.sent[-1].as_vector(), h.policy.action.as_vector())
    h.fabric(0.96, 0.03)
    h.pads(0.0, 0.0)
    assert h.tick() == HANDOFF  # handoff preempts coarse: its request wins
    assert h.arms.sent[-1].left.fz == 0.0  # pads lift/move in the air before pressing
    assert h.read(keys.GRASPS).shape == (2, 2)


def test_a_stopped_tree_leaves_the_arms_holding(template):
    h = TreeHarness(template)
    h.fabric(0.96, 0.03)
    h.pads(3.0, 3.0)
    assert h.tick() == SERVO
    servo = h.arms.sent[-1]
    h.root.stop(Status.INVALID)  # every running leaf's terminate() files its safe command
    request = h.read(keys.REQUEST)
    assert request.fallback and request.source == SERVO
    send = next(node for node in h.root.iterate() if node.name == "SendArmCommand")
    send.tick_once()  # what a runner does last: send the pending safe command
    held = h.arms.sent[-1]
    np.testing.assert_array_equal(held.as_vector()[[0, 1, 2, 4, 5, 6]], np.zeros(6))
    assert held.left.fz == servo.left.fz > 0  # hold: keep pressing, stop moving


def fault_estop(h):
    h.estop = True


def fault_force(h):
    h.pads(25.0, 3.0)


def fault_stale_arms(h):
    h.arms.frozen_at = h.clock.now - 0.5


def fault_non_finite_estimate(h):
    vertices = h.estimator.next.vertices.copy()
    vertices[0, 0] = np.nan
    h.estimator.next = type(h.estimator.next)(**{**vars(h.estimator.next), "vertices": vertices})


FAULTS = {
    "e-stop": fault_estop,
    "force": fault_force,
    "arm state": fault_stale_arms,
    "non-finite": fault_non_finite_estimate,
}


@pytest.mark.parametrize("phase", [COARSE, HANDOFF, SERVO, RELEASE])
@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_safety_preempts_every_phase_and_latches(template, phase, fault):
    h = TreeHarness(template)
    drive_to(h, phase)
    FAULTS[fault](h)
    assert h.tick() == STOP
    assert fault in h.read(keys.FAULT)
    assert h.read(keys.PHASE) == "safety"
    np.testing.assert_array_equal(h.arms.sent[-1].as_vector(), LIFT.as_vector())
    # the fault clears, the guards would allow the phase again: the stop stays latched
    h.estop = False
    h.arms.frozen_at = None
    h.fabric(0.99, 0.001)
    h.pads(3.0, 3.0)
    assert h.tick() == STOP
    assert h.root.status == Status.RUNNING  # pads still pressing: lifting
    h.pads(0.0, 0.0)
    assert h.tick() == STOP
    assert h.root.status == Status.SUCCESS  # lifted: the episode ends with a safety stop


def test_lost_perception_falls_back_to_coarse_then_stops(template):
    h = TreeHarness(template)
    drive_to(h, SERVO)
    h.estimator.next = None  # the estimator yields nothing any more
    history = [h.tick() for _ in range(22)]
    # fresh until 0.5 s (servo), stale for VS until 1.0 s (coarse), then perception is lost
    assert history[:10] == [SERVO] * 10
    assert history[10:19] == [COARSE] * 9
    assert history[-1] == STOP
    assert "fabric estimate" in h.read(keys.FAULT)


def test_the_estimator_runs_at_its_own_rate_in_tick_time(template):
    h = TreeHarness(template, scripted_config(), estimator_rate_hz=10.0)
    h.fabric(0.5, 0.2)
    for _ in range(6):
        h.tick()
    assert h.estimator.calls == pytest.approx([0.0, 0.1, 0.2])
    assert h.read(keys.ESTIMATE_AGE) == pytest.approx(0.05)
    assert h.read(keys.TARGET) is h.target
    assert all(target is h.target for target in h.estimator.targets)  # the task's target


def test_without_visual_servo_the_coarse_policy_runs_for_its_budget_then_releases(template):
    config = scripted_config(visual_servo=False, coarse_only_duration_s=0.5)
    h = TreeHarness(template, config)
    names = {node.name for node in h.root.iterate()}
    assert "ServoPhase" not in names and "HandoffPhase" not in names
    h.fabric(0.99, 0.001)  # flat and aligned: the full tree would hand off; this one cannot
    h.pads(3.0, 3.0)
    history = [h.tick() for _ in range(12)]
    assert history == [COARSE] * 10 + [RELEASE] * 2


def test_the_tree_renders_without_hardware():
    text = py_trees.display.ascii_tree(create_root())
    phases = ("Sense2BB", "Tasks", "Safety", "Done", "ServoPhase", "HandoffPhase", "CoarsePhase")
    assert all(name in text for name in phases)


def test_every_tick_goes_through_the_dual_arm_controller(template):
    from control.controller import DualArmController

    h = TreeHarness(template, controller=DualArmController())
    drive_to(h, SERVO)
    sent = h.arms.sent[-1]
    assert sent.left.profile is not None and sent.right.profile is not None  # smoothed
    assert sent.left.fz > 0 and sent.right.fz > 0
    assert (
        "ServoToTarget"
        in next(node for node in h.root.iterate() if node.name == "SendArmCommand").feedback_message
    )


def test_coarse_pulls_are_bounded_by_the_grasped_fabric_and_servoing_by_the_filter_band(template):
    from control.grasp_span import grasp_span

    h = TreeHarness(template)
    h.fabric(0.5, 0.2)
    h.pads(3.0, 3.0)
    assert h.tick() == COARSE
    pads = np.array([[-0.1, 0.05], [0.1, -0.05]])
    expected = grasp_span(template, h.read(keys.ESTIMATE).vertices, pads)
    assert h.controller.grasp_spans[-1] == pytest.approx(expected)
    assert expected[1] > np.linalg.norm(pads[1] - pads[0])  # rest length + stretch allowance
    h.fabric(0.96, 0.03)
    assert h.tick() == SERVO
    assert h.controller.grasp_spans[-1] is None


def test_a_wrinkled_panel_on_the_target_centroid_is_not_done(template):
    h = TreeHarness(template)
    h.fabric(0.80, 0.004, 0.001)  # ‖ē‖ and θ within tolerance, but wrinkled
    assert [h.tick() for _ in range(6)] == [COARSE] * 6
    h.fabric(0.99, 0.004, 0.001)  # flattened in place: converged after K = 3 ticks
    h.pads(3.0, 3.0)
    assert [h.tick() for _ in range(4)] == [SERVO, SERVO, RELEASE, RELEASE]


def test_once_done_the_release_runs_to_the_end_whatever_the_estimate_says(template):
    h = TreeHarness(template)
    h.fabric(0.99, 0.004, 0.001)
    h.pads(3.0, 3.0)
    assert [h.tick() for _ in range(3)] == [SERVO, SERVO, RELEASE]
    h.fabric(0.99, 0.012, 0.02)  # the estimate jumps past the leave tolerance while releasing
    assert [h.tick() for _ in range(3)] == [RELEASE] * 3
    h.fabric(0.70, 0.012, 0.02)  # even a wrinkled estimate: the pads only lift and leave
    assert h.tick() == RELEASE and h.root.status == Status.RUNNING
    h.fabric(0.99, 0.004, 0.001)  # seen with the pads home, the panel is placed
    h.pads(0.0, 0.0, at_home=True)
    assert h.tick() == CONFIRM and h.root.status == Status.SUCCESS


def test_a_placement_found_off_at_home_is_taken_up_again(template):
    h = TreeHarness(template)
    h.fabric(0.99, 0.004, 0.001)  # the estimate while pressing: converged
    h.pads(3.0, 3.0)
    assert [h.tick() for _ in range(3)] == [SERVO, SERVO, RELEASE]
    h.fabric(0.99, 0.012, 0.001)  # with the pads home, the whole panel shows 12 mm
    h.pads(0.0, 0.0, at_home=True)
    assert h.tick() == HANDOFF and h.root.status == Status.RUNNING  # grasped again
    (check,) = h.read(keys.PLACEMENTS)
    assert check.retake and "‖ē‖ 12.0 mm" in check.fault
    h.pads(3.0, 3.0)
    assert h.tick() == SERVO
    h.fabric(0.99, 0.004, 0.001)
    assert [h.tick() for _ in range(3)] == [SERVO, SERVO, RELEASE]  # K = 3 from zero
    h.pads(0.0, 0.0, at_home=True)
    assert h.tick() == CONFIRM and h.root.status == Status.SUCCESS
    assert h.read(keys.PLACEMENTS)[-1].confirmed


def test_without_the_check_the_episode_ends_at_home_as_in_the_method(template):
    h = TreeHarness(template, scripted_config(placement=PlacementConfig(check=False)))
    assert CONFIRM not in {node.name for node in h.root.iterate()}
    h.fabric(0.99, 0.004, 0.001)
    h.pads(3.0, 3.0)
    assert [h.tick() for _ in range(3)] == [SERVO, SERVO, RELEASE]
    h.fabric(0.99, 0.012, 0.001)
    h.pads(0.0, 0.0, at_home=True)
    assert h.tick() == RELEASE and h.root.status == Status.SUCCESS
    assert h.read(keys.PLACEMENTS) is None


def test_done_needs_k_consecutive_fresh_estimates_after_a_rewrinkle(template):
    h = TreeHarness(template)  # K = 3
    h.pads(3.0, 3.0)
    h.fabric(0.99, 0.004, 0.001)
    assert [h.tick() for _ in range(2)] == [SERVO, SERVO]  # two in tolerance, one short of K
    h.fabric(0.80, 0.004, 0.001)  # re-wrinkled: HasConverged is not evaluated for five ticks
    assert [h.tick() for _ in range(5)] == [COARSE] * 5
    h.fabric(0.99, 0.004, 0.001)  # flat again: the count starts from zero
    assert [h.tick() for _ in range(4)] == [SERVO, SERVO, RELEASE, RELEASE]


def test_done_counts_fresh_estimates_not_ticks(template):
    h = TreeHarness(template, estimator_rate_hz=10.0)  # K = 3 estimates, two ticks each
    h.pads(3.0, 3.0)
    h.fabric(0.99, 0.004, 0.001)
    history = [h.tick() for _ in range(6)]
    assert history == [SERVO] * 4 + [RELEASE] * 2  # the third estimate arrives on tick 5


def test_servo_entry_is_judged_against_the_enter_force_after_a_gap(template):
    h = TreeHarness(template)
    drive_to(h, SERVO)  # grasping at 3 N: the grasp guard is on
    h.fabric(0.80, 0.03)  # re-wrinkled: the servo guards below IsFabricFlat are not ticked
    h.pads(2.2, 2.2)  # between the leave (2.0 N) and the enter (2.5 N) force
    assert [h.tick() for _ in range(3)] == [COARSE] * 3
    h.fabric(0.96, 0.03)
    assert h.tick() == HANDOFF  # 2.2 N < 2.5 N: not grasping yet, whatever the guard once was
    h.pads(2.5, 2.5)
    assert h.tick() == SERVO
