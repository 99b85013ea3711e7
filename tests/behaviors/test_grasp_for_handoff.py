"""GraspForHandoff's bounded attempts: distinct grasps, giving up, the pause and its reasons."""

import numpy as np
import pytest
from behavior_fakes import HoldingController
from tree_harness import COARSE, HANDOFF, SERVO, TreeHarness, scripted_config

from behaviors import keys
from behaviors.config import HandoffConfig

QUICK = HandoffConfig(no_progress_s=0.5, attempt_timeout_s=1.0, max_attempts=2, pause_s=1.0)


def harness(template, controller=None, handoff=QUICK) -> TreeHarness:
    h = TreeHarness(template, scripted_config(handoff=handoff), controller=controller)
    h.fabric(0.96, 0.03)  # flat and roughly aligned: the handoff's guards hold
    h.pads(0.0, 0.0)  # the fake arms never move: the pads cannot reach their points
    return h


def test_stalled_attempts_retry_on_distinct_points_then_give_way_to_coarse(template):
    h = harness(template)
    history, grasps = [], []
    for _ in range(50):
        history.append(h.tick())
        points = h.read(keys.GRASPS)
        if not grasps or not np.array_equal(points, grasps[-1]):
            grasps.append(points)
    # two attempts of 0.5 s without progress (10 ticks each), then 1 s of coarse, then again
    assert history[:20] == [HANDOFF] * 20
    assert history[20:40] == [COARSE] * 20
    assert history[40:] == [HANDOFF] * 10
    first, second = grasps[0], grasps[1]
    gaps = np.linalg.norm(second[:, None, :] - first[None, :, :], axis=2)
    assert gaps.min() >= QUICK.distinct_m  # the retry grasps elsewhere
    stalls = h.read(keys.STALLS)
    assert len(stalls) == 1
    assert "handoff: 2 grasp attempts failed" in stalls[0] and "stopped short" in stalls[0]
    assert h.read(keys.FAULT) == ""


def test_the_reason_names_a_safety_filter_that_holds_the_pads_back(template):
    h = harness(template, controller=HoldingController())
    for _ in range(22):
        h.tick()
    (stall,) = h.read(keys.STALLS)
    assert "safety filter held the motion back (0% of the requested speed" in stall


def test_the_reason_names_pads_that_press_without_a_grasp(template):
    h = harness(template)
    h.tick()
    points = h.read(keys.GRASPS)
    for _ in range(25):  # the pads arrive at their points but F_z stays under the grasp force
        h.arms.state = type(h.arms.state)(
            *(
                type(arm)([*xy, 0.0], force=[0.0, 0.0, 1.5], timestamp=0.0)
                for arm, xy in zip((h.arms.state.left, h.arms.state.right), points, strict=True)
            )
        )
        h.tick()
        points = h.read(keys.GRASPS)
    (stall,) = h.read(keys.STALLS)
    assert "pressing on the points without a grasp, F_z=(1.5, 1.5) N" in stall


def test_a_grasp_within_the_attempt_hands_over_to_servoing(template):
    h = harness(template)
    assert [h.tick() for _ in range(5)] == [HANDOFF] * 5
    h.pads(3.0, 3.0)
    assert h.tick() == SERVO
    assert h.read(keys.STALLS) == ()


def test_a_new_target_ends_the_pause(template):
    h = harness(template)
    history = [h.tick() for _ in range(21)]
    assert history[-1] == COARSE  # paused
    keys.write(h.runtime, keys.TARGET, h.target.copy())  # the runtime's next target
    assert h.tick() == HANDOFF


def test_the_handoff_config_refuses_inconsistent_limits():
    with pytest.raises(ValueError, match="no_progress_s"):
        HandoffConfig(no_progress_s=5.0, attempt_timeout_s=2.0)
    with pytest.raises(ValueError, match="max_attempts"):
        HandoffConfig(max_attempts=0)


def pads_at(h: TreeHarness, points: np.ndarray, fz: float, offset: float = 0.0) -> None:
    arms = (h.arms.state.left, h.arms.state.right)
    h.arms.state = type(h.arms.state)(
        *(
            type(arm)([xy[0] + offset, xy[1], 0.0], force=[0.0, 0.0, fz], timestamp=0.0)
            for arm, xy in zip(arms, points, strict=True)
        )
    )


def test_the_reason_names_pads_that_slip_off_their_points(template):
    h = harness(template)
    h.tick()
    for tick in range(40):  # on the points, then 3 cm off them, pressing lightly, in turn
        pads_at(h, h.read(keys.GRASPS), 1.5, offset=0.03 * (tick % 2))
        h.tick()
    stall = h.read(keys.STALLS)[0]
    assert "the pads slipped off their points" in stall


def test_the_reason_names_a_pad_that_does_not_lift(template):
    h = harness(template)
    h.pads(1.0, 1.0)  # touching the fabric away from the points: the transfer lifts first
    for _ in range(22):
        h.tick()
    assert "a pad did not lift off the fabric, F_z=(1.0, 1.0) N" in h.read(keys.STALLS)[0]


def test_without_distinct_points_left_the_handoff_gives_up_at_once(template):
    far_apart = HandoffConfig(no_progress_s=0.5, attempt_timeout_s=1.0, distinct_m=2.0)
    h = harness(template, handoff=far_apart)
    history = [h.tick() for _ in range(12)]
    assert history == [HANDOFF] * 10 + [COARSE] * 2  # one attempt, then nothing left to try
    assert "no distinct grasp points left" in h.read(keys.STALLS)[0]


def test_a_handoff_ended_again_and_again_by_its_guards_gives_up_on_its_total_time(template):
    budget = HandoffConfig(no_progress_s=2.0, attempt_timeout_s=5.0, max_total_s=1.0, pause_s=1.0)
    h = harness(template, handoff=budget)
    history = []
    for _ in range(6):  # a noisy Φ̂: 0.4 s flat enough for the handoff, 0.2 s not
        for flatness, ticks in ((0.96, 8), (0.92, 4)):
            h.fabric(flatness, 0.03)
            history += [h.tick() for _ in range(ticks)]
    # 0.35 s of handoff time per entry (7 periods between 8 ticks): 1 s in all on the third
    assert history[:24] == ([HANDOFF] * 8 + [COARSE] * 4) * 2
    assert history[24:31] == [HANDOFF] * 7
    assert history[31:51] == [COARSE] * 20  # the pause: 1 s of coarse whatever Φ̂ says
    assert history[51:56] == [HANDOFF] * 5
    (stall,) = h.read(keys.STALLS)
    assert "in the handoff over 3 entries without a grasp (its guards ended it 2 times)" in stall


def test_a_handover_to_servoing_renews_the_total_budget(template):
    budget = HandoffConfig(no_progress_s=2.0, attempt_timeout_s=5.0, max_total_s=1.0, pause_s=1.0)
    h = harness(template, handoff=budget)
    for _ in range(3):  # 0.7 s of handoff, then a grasp hands over to servoing
        assert [h.tick() for _ in range(15)] == [HANDOFF] * 15
        h.pads(3.0, 3.0)
        assert h.tick() == SERVO
        h.pads(0.0, 0.0)
    assert h.read(keys.STALLS) == ()
