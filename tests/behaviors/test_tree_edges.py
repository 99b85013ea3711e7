"""Every edge of the RTFF tree and every hysteresis band in it, tick by tick via create_root.

Each script row is (ticks, Φ, ‖ē‖ m, F_z left N, F_z right N, expected active leaf); the row's
values hold for its ticks and the active leaf of ``Tasks`` is asserted on every one of them.
"""

from dataclasses import replace

import numpy as np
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
from control.grasp_points import GraspPointConfig


def run_script(h: TreeHarness, script) -> None:
    ticks_so_far = 0
    for ticks, flatness, error, left, right, expected in script:
        h.fabric(flatness, error)
        h.pads(left, right)
        for _ in range(ticks):
            active = h.tick()
            ticks_so_far += 1
            assert active == expected, (ticks_so_far, flatness, error, left, right)


EDGES = {
    # servo → handoff: a pad's force falls below the leave force (2.0 N), the panel still flat
    "servo to handoff when a grasp is lost": [
        (3, 0.96, 0.03, 3.0, 3.0, SERVO),
        (2, 0.96, 0.03, 2.05, 3.0, SERVO),  # inside the band: still grasping
        (2, 0.96, 0.03, 1.95, 3.0, HANDOFF),
    ],
    # servo → coarse: ‖ē‖ leaves its band (on at 50 mm, off above 60 mm)
    "servo to coarse when the alignment is lost": [
        (3, 0.96, 0.03, 3.0, 3.0, SERVO),
        (2, 0.96, 0.059, 3.0, 3.0, SERVO),
        (2, 0.96, 0.061, 3.0, 3.0, COARSE),
        (2, 0.96, 0.055, 3.0, 3.0, COARSE),  # back inside the band: not below the enter 50 mm
        (2, 0.96, 0.049, 3.0, 3.0, SERVO),
    ],
    # servo → coarse: Φ leaves its band (on at 0.95, off below 0.93)
    "servo to coarse when the panel re-wrinkles": [
        (3, 0.96, 0.03, 3.0, 3.0, SERVO),
        (2, 0.931, 0.03, 3.0, 3.0, SERVO),
        (2, 0.929, 0.03, 3.0, 3.0, COARSE),
        (2, 0.945, 0.03, 3.0, 3.0, COARSE),
        (2, 0.951, 0.03, 3.0, 3.0, SERVO),
    ],
    # coarse → handoff → servo: every guard must reach its enter threshold
    "coarse to handoff to servo at the enter thresholds": [
        (2, 0.949, 0.03, 0.0, 0.0, COARSE),
        (2, 0.96, 0.051, 0.0, 0.0, COARSE),
        (2, 0.95, 0.05, 0.0, 0.0, HANDOFF),
        (2, 0.95, 0.05, 2.49, 3.0, HANDOFF),
        (2, 0.95, 0.05, 2.5, 2.5, SERVO),
    ],
    # handoff → coarse: the flat panel wrinkles or drifts before the grasp
    "handoff to coarse when the panel re-wrinkles": [
        (2, 0.96, 0.03, 0.0, 0.0, HANDOFF),
        (2, 0.94, 0.03, 0.0, 0.0, HANDOFF),  # inside the Φ band
        (2, 0.92, 0.03, 0.0, 0.0, COARSE),
    ],
    "handoff to coarse when the alignment is lost": [
        (2, 0.96, 0.03, 0.0, 0.0, HANDOFF),
        (2, 0.96, 0.058, 0.0, 0.0, HANDOFF),
        (2, 0.96, 0.062, 0.0, 0.0, COARSE),
    ],
    # handoff ↔ servo with hovering forces: no chatter inside the band
    "grasp force hovering in its band does not chatter": [
        (2, 0.96, 0.03, 2.6, 2.6, SERVO),
        (6, 0.96, 0.03, 2.2, 2.3, SERVO),
        (2, 0.96, 0.03, 1.9, 2.3, HANDOFF),
        (6, 0.96, 0.03, 2.2, 2.3, HANDOFF),
        (2, 0.96, 0.03, 2.6, 2.6, SERVO),
    ],
}


@pytest.mark.parametrize("edge", sorted(EDGES))
def test_edge(template, edge):
    h = TreeHarness(template)
    run_script(h, EDGES[edge])
    assert h.read(keys.FAULT) == ""
    assert h.root.status == Status.RUNNING


def test_hovering_values_do_not_chatter(template):
    h = TreeHarness(template)
    drive_to(h, SERVO)
    rng = np.random.default_rng(0)
    history = []
    for _ in range(40):  # Φ, ‖ē‖ and F_z wander inside their bands, every tick a new value
        h.fabric(rng.uniform(0.931, 0.949), rng.uniform(0.051, 0.059))
        h.pads(*rng.uniform(2.01, 2.49, size=2))
        history.append(h.tick())
    assert history == [SERVO] * 40
    h.fabric(0.5, 0.2)
    h.pads(0.0, 0.0)
    assert h.tick() == COARSE
    history = []
    for _ in range(40):  # the same wandering seen from the coarse phase: nothing to enter
        h.fabric(rng.uniform(0.931, 0.949), rng.uniform(0.051, 0.059))
        h.pads(*rng.uniform(2.01, 2.49, size=2))
        history.append(h.tick())
    assert history == [COARSE] * 40


def test_an_estimate_age_hovering_in_its_band_does_not_chatter(template):
    # estimates every 0.4 s: the age runs 0.05 … 0.40 s, past the enter age (0.25 s) but inside
    # the leave age (0.5 s)
    h = TreeHarness(template, estimator_rate_hz=2.5)
    h.fabric(0.96, 0.03)
    h.pads(3.0, 3.0)
    history = [h.tick() for _ in range(40)]
    assert history == [SERVO] * 40
    ages = []
    for _ in range(8):
        h.tick()
        ages.append(h.read(keys.ESTIMATE_AGE))
    assert max(ages) > 0.25


def test_a_stale_estimate_is_not_acted_on_until_it_is_fresh_again(template):
    h = TreeHarness(template, estimator_rate_hz=2.5)
    h.fabric(0.5, 0.2)  # coarse first, so that the servo guards are off
    assert h.tick() == COARSE
    h.fabric(0.96, 0.03)
    h.pads(3.0, 3.0)
    # the next estimate arrives at 0.4 s; until then the wrinkled one is current
    history = [h.tick() for _ in range(9)]
    assert history == [COARSE] * 7 + [SERVO] * 2


def test_handoff_gives_way_to_coarse_when_no_grasp_points_exist(template):
    h = TreeHarness(template, scripted_config(grasp_points=GraspPointConfig(margin_m=1.0)))
    h.fabric(0.96, 0.03)  # flat and aligned, but no vertex lies a metre inside the panel
    assert [h.tick() for _ in range(3)] == [COARSE] * 3
    grasp = next(node for node in h.root.iterate() if node.name == HANDOFF)
    assert "no grasp points" in grasp.feedback_message
    assert h.policy.resets == 1  # the coarse phase kept running, it was not re-entered


def test_done_holds_through_the_release_and_ends_the_episode(template):
    h = TreeHarness(template)
    drive_to(h, RELEASE)
    h.pads(3.0, 3.0)
    assert h.tick() == RELEASE and h.root.status == Status.RUNNING
    h.pads(0.0, 0.0, at_home=True)
    assert h.tick() == CONFIRM and h.root.status == Status.SUCCESS


def test_a_handoff_survives_two_low_flatness_estimates_and_ends_on_the_third(template):
    h = TreeHarness(template, scripted_config(flatness_leave_estimates=3))
    h.fabric(0.96, 0.03)
    assert [h.tick() for _ in range(2)] == [HANDOFF] * 2
    h.fabric(0.92, 0.03)  # below the leave threshold: one, two estimates still hand off
    assert [h.tick() for _ in range(2)] == [HANDOFF] * 2
    h.fabric(0.94, 0.03)  # back inside the band: the count starts again
    assert h.tick() == HANDOFF
    h.fabric(0.92, 0.03)
    assert [h.tick() for _ in range(3)] == [HANDOFF, HANDOFF, COARSE]
    h.fabric(0.94, 0.03)  # off: re-entering needs the enter threshold
    assert h.tick() == COARSE


def test_the_flatness_count_is_of_fresh_estimates_not_ticks(template):
    config = scripted_config(flatness_leave_estimates=2)
    h = TreeHarness(template, config, estimator_rate_hz=10.0)  # an estimate every other tick
    h.fabric(0.96, 0.03)
    h.pads(3.0, 3.0)
    while h.tick() != SERVO:
        pass
    if h.ticks % 2 == 1:
        assert h.tick() == SERVO  # line up: the next tick brings a new estimate
    h.fabric(0.80, 0.03)  # re-wrinkled
    assert [h.tick() for _ in range(4)] == [SERVO, SERVO, COARSE, COARSE]


def test_the_placement_check_waits_for_an_estimate_taken_at_home(template):
    h = TreeHarness(template, estimator_rate_hz=10.0)  # estimates on even ticks only
    h.fabric(0.99, 0.004, 0.001)
    h.pads(3.0, 3.0)
    while h.tick() != RELEASE:
        pass
    if h.ticks % 2 == 0:
        assert h.tick() == RELEASE  # still pressing: the pads lift first
    h.pads(0.0, 0.0, at_home=True)  # home on an odd tick: the latest estimate is from before
    assert (h.tick(), h.root.status) == (CONFIRM, Status.RUNNING)
    assert h.read(keys.PLACEMENTS) == ()
    assert (h.tick(), h.root.status) == (CONFIRM, Status.SUCCESS)
    assert len(h.read(keys.PLACEMENTS)) == 1


def test_without_visual_servo_the_budget_starts_again_with_each_target(template):
    config = scripted_config(visual_servo=False, coarse_only_duration_s=0.5)
    h = TreeHarness(template, config)
    h.fabric(0.5, 0.2)
    assert [h.tick() for _ in range(11)] == [COARSE] * 10 + [RELEASE]
    h.root.stop(Status.INVALID)  # what the runtime does between targets
    keys.write(h.runtime, keys.TARGET, h.target.copy())
    assert [h.tick() for _ in range(11)] == [COARSE] * 10 + [RELEASE]


def test_servoing_holds_while_the_pads_hide_too_much_of_the_panel(template):
    h = TreeHarness(template, scripted_config(servo_max_occlusion=0.4))
    drive_to(h, SERVO)
    moving = h.arms.sent[-1]
    assert np.abs(moving.as_vector()[[0, 1, 2, 4, 5, 6]]).max() > 0  # servoing moves the pads
    h.estimator.next = replace(h.estimator.next, occlusion_fraction=0.41)
    assert h.tick() == SERVO
    held = h.arms.sent[-1]
    np.testing.assert_array_equal(held.as_vector()[[0, 1, 2, 4, 5, 6]], np.zeros(6))
    assert held.left.fz == moving.left.fz and held.right.fz == moving.right.fz  # still pressing
    servo = next(node for node in h.root.iterate() if node.name == SERVO)
    assert "hide 41%" in servo.feedback_message
    h.estimator.next = replace(h.estimator.next, occlusion_fraction=0.39)
    assert h.tick() == SERVO
    np.testing.assert_array_equal(h.arms.sent[-1].as_vector(), moving.as_vector())
    gate_off = TreeHarness(template, scripted_config(servo_max_occlusion=None))
    drive_to(gate_off, SERVO)
    gate_off.estimator.next = replace(gate_off.estimator.next, occlusion_fraction=0.9)
    gate_off.tick()
    np.testing.assert_array_equal(gate_off.arms.sent[-1].as_vector(), moving.as_vector())


def test_the_coarse_phase_holds_still_while_the_estimate_is_stale(template):
    h = TreeHarness(template)
    h.fabric(0.5, 0.2)
    assert h.tick() == COARSE
    moving = h.arms.sent[-1]
    h.estimator.next = None  # the estimator yields nothing any more: the estimate ages
    for _ in range(10):  # up to 0.5 s old: the coarse policy still acts on it
        assert h.tick() == COARSE
        np.testing.assert_array_equal(h.arms.sent[-1].as_vector(), moving.as_vector())
    assert h.tick() == COARSE
    held = h.arms.sent[-1]
    np.testing.assert_array_equal(held.as_vector()[[0, 1, 2, 4, 5, 6]], np.zeros(6))
    assert held.left.fz == moving.left.fz  # pressing as before, not moving
    coarse = next(node for node in h.root.iterate() if node.name == COARSE)
    assert "holding: the fabric estimate is 0.55 s old" in coarse.feedback_message


def test_an_arm_link_that_fails_keeps_the_last_state_until_it_is_too_old(template):
    h = TreeHarness(template)
    drive_to(h, SERVO)
    h.arms.failing = True
    history = [h.tick() for _ in range(7)]
    # the last state ages from its capture; the safety limit is 0.25 s
    assert history == [SERVO] * 5 + [STOP] * 2
    assert "arm state 0.30 s old" in h.read(keys.FAULT)
    read = next(node for node in h.root.iterate() if node.name == "ReadArms")
    assert "arm read failed (ConnectionError: arm link down)" in read.feedback_message


def test_a_camera_that_fails_keeps_the_last_frame_until_it_is_too_old(template):
    h = TreeHarness(template)
    drive_to(h, COARSE)
    h.camera.failing = True
    history = [h.tick() for _ in range(22)]
    assert STOP not in history[:20] and history[-1] == STOP
    assert "camera frame" in h.read(keys.FAULT) or "fabric estimate" in h.read(keys.FAULT)
    sense = next(node for node in h.root.iterate() if node.name == "EstimateFabric")
    assert "camera read failed (TimeoutError" in sense.feedback_message


def test_a_hardware_fault_stops_the_tree_on_its_tick_and_names_the_stop(template):
    h = TreeHarness(template)
    drive_to(h, SERVO)
    assert h.tick() == SERVO and h.read(keys.HARDWARE_FAULT) == ""
    h.hardware_fault = "CAN: no left arm state for 60 ms (limit 50 ms)"
    assert h.tick() == STOP
    assert h.read(keys.FAULT) == "CAN: no left arm state for 60 ms (limit 50 ms)"
    h.hardware_fault = ""  # the stop latches: a human must look at it
    assert h.tick() == STOP
    read = next(node for node in h.root.iterate() if node.name == "ReadArms")
    assert "CAN" not in read.feedback_message


def test_a_hardware_fault_that_cannot_be_read_is_a_fault(template):
    h = TreeHarness(template)
    drive_to(h, COARSE)
    h.hardware_fault = OSError("link gone")
    assert h.tick() == STOP
    assert h.read(keys.FAULT) == "hardware fault unreadable (OSError: link gone)"
