import numpy as np
import pytest
from kinematic_arms import KinematicArms

from control.policies.pad_script import (
    PadMotionConfig,
    PadScript,
    Stage,
    rigid_motion,
    straight_pull,
)

DT = 0.05


def run(script, arms, max_ticks=2000):
    stages = []
    for _ in range(max_ticks):
        if script.finished:
            break
        command = script.step(arms.state(), DT)
        stages.append(script.stage)
        arms.apply(command, DT)
    return stages


def test_a_pull_lifts_moves_presses_drags_and_releases_in_that_order():
    arms = KinematicArms([-0.3, 0.0], [0.3, 0.0])
    grasps = np.array([[-0.1, 0.05], [0.1, 0.05]])
    pull = np.array([[-0.02, 0.0], [0.02, 0.0]])
    script = PadScript(grasps, straight_pull(grasps, pull), 0.4, PadMotionConfig(), "pull")
    stages = run(script, arms)
    assert script.stage is Stage.DONE, script.failure
    order = [s for i, s in enumerate(stages) if i == 0 or s != stages[i - 1]]
    assert order == [Stage.MOVE, Stage.PRESS, Stage.DRAG, Stage.RELEASE, Stage.DONE]
    np.testing.assert_allclose(arms.xy, grasps + pull, atol=0.004)
    assert np.all(arms.z > 0.01) and np.all(arms.force == 0)


def test_pads_never_move_while_descending_or_before_both_press():
    arms = KinematicArms([-0.2, 0.1], [0.25, -0.1])
    grasps = np.array([[-0.1, 0.0], [0.1, 0.0]])
    config = PadMotionConfig()
    script = PadScript(
        grasps, straight_pull(grasps, np.array([[-0.05, 0], [0.05, 0]])), 1.0, config, "pull"
    )
    run(script, arms)
    for _, _, moving, touching, fz in arms.log:
        if moving and touching:
            assert fz == config.press_force  # only full-force drags touch the fabric while moving
    first_press = min(t for t, _, _, _, fz in arms.log if fz > 0)
    first_drag = min(t for t, _, moving, touching, fz in arms.log if moving and fz > 0)
    assert first_drag > first_press  # pressed in place first, dragged after


def test_rigid_motion_keeps_the_pad_distance():
    grasps = np.array([[-0.15, 0.0], [0.15, 0.02]])
    path = rigid_motion(grasps, np.array([0.0, 0.0]), np.array([0.05, -0.03]), np.radians(40))
    span = np.linalg.norm(grasps[1] - grasps[0])
    for s in np.linspace(0, 1, 11):
        points, yaw = path(s)
        assert np.linalg.norm(points[1] - points[0]) == pytest.approx(span)
        assert yaw == pytest.approx(s * np.radians(40))
    end, _ = path(1.0)
    c, n = np.cos(np.radians(40)), np.sin(np.radians(40))
    np.testing.assert_allclose(end[0], np.array([[c, -n], [n, c]]) @ grasps[0] + [0.05, -0.03])


def test_a_stage_that_cannot_finish_gives_up():
    class Stuck(KinematicArms):
        def apply(self, command, dt):  # never presses: the pads hover forever
            self.time += dt

    arms = Stuck([0.0, 0.0], [0.2, 0.0])
    grasps = np.array([[0.0, 0.0], [0.2, 0.0]])
    script = PadScript(
        grasps,
        straight_pull(grasps, np.zeros((2, 2))),
        1.0,
        PadMotionConfig(stage_timeout=2.0),
        "x",
    )
    run(script, arms)
    assert script.stage is Stage.FAILED
    assert "press timed out" in script.failure


def test_motion_config_is_validated():
    with pytest.raises(ValueError, match="grasp_force .* must be below press_force"):
        PadMotionConfig(press_force=2.0, grasp_force=2.5)
    with pytest.raises(ValueError, match="drag_speed must be finite and > 0"):
        PadMotionConfig(drag_speed=0.0)


def test_a_drag_the_fabric_holds_back_ends_in_a_release():
    class Held(KinematicArms):
        """The right pad cannot move while it presses (the fabric or the filter holds it)."""

        def apply(self, command, dt):
            right = self.xy[1].copy()
            super().apply(command, dt)
            if self.force[1] > 0:
                self.xy[1] = right

    arms = Held([-0.3, 0.0], [0.3, 0.0])
    grasps = np.array([[-0.1, 0.0], [0.1, 0.0]])
    config = PadMotionConfig()
    pull = np.array([[0.0, 0.0], [0.1, 0.0]])
    script = PadScript(grasps, straight_pull(grasps, pull), 2.0, config, "pull")
    stages = run(script, arms)
    assert script.stage is Stage.DONE
    drag_ticks = stages.count(Stage.DRAG)
    assert drag_ticks * DT < 1.0  # ended once the lag passed max_drag_lag, not after 2 s + 2 s
    assert np.linalg.norm(arms.xy[1] - grasps[1]) < config.max_drag_lag
