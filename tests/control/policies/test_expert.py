import numpy as np
import pytest
from fabric_shapes import folded_flap, ridge
from kinematic_arms import KinematicArms

from control.policies.base import CoarsePolicyConfig, CoarsePolicyContext
from control.policies.expert import (
    ExpertConfig,
    ScriptedExpert,
    alignment_grasps,
    flatten_grasps,
    plan_alignment,
    plan_flatten,
    plan_restore,
    restore_grasps,
)
from control.policies.wrinkles import PanelGeometry, find_wrinkles
from perception.metrics import flatness, place_mesh, planar_pose_error, target_mesh


@pytest.fixture(scope="module")
def geometry(template):
    return PanelGeometry(template)


def test_flatten_grasps_lie_on_flat_fabric_on_both_sides_of_the_ridge(geometry, template):
    config = ExpertConfig()
    for yaw in (0.0, 1.0, 2.2):
        local, _ = ridge(template.vertices)
        mesh = place_mesh(local, 0.0, 0.05, yaw)
        wrinkle = find_wrinkles(geometry, mesh)[0]
        a, b = flatten_grasps(geometry, mesh, wrinkle, config)
        assert mesh[a, 2] <= config.height_tolerance and mesh[b, 2] <= config.height_tolerance
        side_a = (mesh[a, :2] - wrinkle.centre) @ wrinkle.normal
        side_b = (mesh[b, :2] - wrinkle.centre) @ wrinkle.normal
        assert side_a * side_b < 0
        assert min(abs(side_a), abs(side_b)) > wrinkle.half_width
        assert geometry.boundary_distance[[a, b]].min() >= config.edge_margin


def test_pulling_the_grasps_apart_by_the_plan_removes_the_missing_length(geometry, template):
    local, drawn = ridge(template.vertices)
    wrinkle = find_wrinkles(geometry, local)[0]
    arms = KinematicArms([-0.3, 0.0], [0.3, 0.0])
    script = plan_flatten(geometry, local, wrinkle, arms.state(), ExpertConfig())
    start, _ = script.path(0.0)
    end, _ = script.path(1.0)
    pull = np.linalg.norm(end[1] - end[0]) - np.linalg.norm(start[1] - start[0])
    assert drawn * 0.7 < pull < drawn + 0.02
    # opposing motions: each pad moves away from the other
    assert (end[0] - start[0]) @ (start[0] - start[1]) > 0
    assert (end[1] - start[1]) @ (start[1] - start[0]) > 0


def test_alignment_grasps_are_far_apart_and_flat(geometry, template):
    config = ExpertConfig()
    mesh = place_mesh(template.vertices, 0.02, 0.0, 0.4)
    a, b = alignment_grasps(geometry, mesh, config)
    assert np.linalg.norm(mesh[a, :2] - mesh[b, :2]) >= 0.25
    assert geometry.boundary_distance[[a, b]].min() >= config.edge_margin


def test_a_rigid_move_reduces_the_pose_error(geometry, template):
    target = target_mesh(template, 0.0, 0.0, 0.0)
    current = place_mesh(template.vertices, 0.12, -0.06, np.radians(70))
    arms = KinematicArms([-0.3, 0.0], [0.3, 0.0])
    config = ExpertConfig()
    script = plan_alignment(geometry, current, target, arms.state(), config)
    start, _ = script.path(0.0)
    end, yaw = script.path(1.0)
    # carry the panel rigidly with the pads
    centre = current[:, :2].mean(axis=0)
    c, s = np.cos(yaw), np.sin(yaw)
    moved = current.copy()
    moved[:, :2] = (current[:, :2] - centre) @ np.array([[c, s], [-s, c]]) + centre
    moved[:, :2] += end.mean(axis=0) - (
        (start - centre) @ np.array([[c, s], [-s, c]]) + centre
    ).mean(axis=0)
    before, after = planar_pose_error(current, target), planar_pose_error(moved, target)
    assert abs(after.theta) == pytest.approx(np.radians(70) - config.max_rotation_step, abs=1e-6)
    assert after.translation_norm < before.translation_norm


class _Observation:
    def __init__(self, vertices, target, arms, time):
        self.estimate = type("Estimate", (), {"vertices": vertices})()
        self.target = target
        self.arms = arms
        self.time = time
        self.frame = None


def test_the_expert_never_loops_forever_on_one_wrinkle(template):
    """A wrinkle that never goes away is tried a bounded number of times, each time with another
    grasp pair, then left."""
    local, _ = ridge(template.vertices)
    target = target_mesh(template, 0.0, 0.0, 0.0)
    expert = ScriptedExpert(template)
    arms = KinematicArms([-0.3, 0.0], [0.3, 0.0])
    scripts = [
        expert.plan(local, target, arms.state()) for _ in range(expert.config.max_attempts + 2)
    ]
    pulls = [script for script in scripts if script is not None]
    assert len(pulls) == expert.config.max_attempts
    assert all(script.label.startswith("flatten") for script in pulls)
    for i, first in enumerate(pulls):
        for second in pulls[i + 1 :]:
            moved = [
                np.linalg.norm(first.grasps - order, axis=1).max()
                for order in (second.grasps, second.grasps[::-1])
            ]
            assert min(moved) > expert.config.retry_distance / 2  # a different grasp each time
    assert scripts[-1] is None  # aligned already, the wrinkle given up: wait for the handoff


def test_the_expert_aligns_a_flat_panel_and_waits_when_done(template):
    target = target_mesh(template, 0.0, 0.0, 0.0)
    expert = ScriptedExpert(template)
    arms = KinematicArms([-0.3, 0.0], [0.3, 0.0])
    assert expert.plan(
        place_mesh(template.vertices, 0.1, 0.0, 0.3), target, arms.state()
    ).label.startswith("align")
    assert expert.plan(target, target, arms.state()) is None


def test_the_expert_drives_a_kinematic_rigid_panel_to_the_target(template):
    """Closed loop on a panel that moves rigidly with the pads whenever both press."""
    target = target_mesh(template, 0.05, 0.0, 0.0)
    panel = place_mesh(template.vertices, -0.1, 0.08, np.radians(120))
    arms = KinematicArms([-0.3, 0.0], [0.3, 0.0])
    expert = ScriptedExpert(template)
    for tick in range(3000):
        observation = _Observation(panel, target, arms.state(), tick * 0.05)
        before = arms.xy.copy()
        pressing = np.all(arms.force > 0)
        arms.apply(expert.act(observation), 0.05)
        if pressing and np.all(arms.force > 0):
            panel = _carry(panel, before, arms.xy)
        if expert.script is None and tick > 10:
            break
    pose = planar_pose_error(panel, target)
    assert pose.translation_norm < expert.config.align_tolerance
    assert abs(pose.theta) < expert.config.angle_tolerance
    assert flatness(panel) == 1.0


def _carry(panel, before, after):
    """Move the panel by the rigid motion that takes the two pads from ``before`` to ``after``."""
    old, new = before[1] - before[0], after[1] - after[0]
    angle = np.arctan2(new[1], new[0]) - np.arctan2(old[1], old[0])
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s], [s, c]])
    moved = panel.copy()
    moved[:, :2] = (panel[:, :2] - before.mean(axis=0)) @ rotation.T + after.mean(axis=0)
    return moved


def test_expert_config_is_validated():
    with pytest.raises(ValueError, match="flat_enough must lie in"):
        ExpertConfig(flat_enough=1.5)
    with pytest.raises(ValueError, match="max_attempts must be >= 1"):
        ExpertConfig(max_attempts=0)


def test_the_expert_is_the_coarse_policy_choice_expert_and_takes_the_cells_values(template):
    assert CoarsePolicyConfig.get_choice_class("expert") is ExpertConfig
    default = ExpertConfig()
    assert isinstance(default, CoarsePolicyConfig)
    config = default.with_cell(0.04, (-0.3, 0.3, -0.2, 0.25))
    assert config.control_period == 0.04 and config.workspace == (-0.3, 0.3, -0.2, 0.25)
    np.testing.assert_array_equal(config.workspace_lower, [-0.3, -0.2])
    np.testing.assert_array_equal(config.workspace_upper, [0.3, 0.25])
    assert config.max_attempts == default.max_attempts
    expert = config.build(CoarsePolicyContext(template, 0.025))
    assert isinstance(expert, ScriptedExpert) and expert.config is config


def test_a_folded_rim_flap_is_carried_back_from_an_anchor_behind_it(geometry, template):
    config = ExpertConfig()
    local, flap = folded_flap(template.vertices)
    yaw = 0.4
    mesh = place_mesh(local, 0.0, 0.0, yaw)
    wrinkle = find_wrinkles(geometry, mesh)[0]
    assert set(wrinkle.vertices) <= set(np.flatnonzero(flap))
    assert flatten_grasps(geometry, mesh, wrinkle, config) is None  # no flat fabric beyond it
    anchor, grasp, move = restore_grasps(geometry, mesh, wrinkle, config)
    assert flap[grasp] and not flap[anchor]
    outward = np.array([np.cos(yaw), np.sin(yaw)])  # the template's +x, where the flap belongs
    assert move @ outward > 0.9 * np.linalg.norm(move)
    home = place_mesh(template.vertices, 0.0, 0.0, yaw)[grasp, :2]
    expected = min(np.linalg.norm(home - mesh[grasp, :2]), config.max_pull)
    assert np.linalg.norm(move) == pytest.approx(expected)
    before = np.linalg.norm(mesh[grasp, :2] - mesh[anchor, :2])
    after = np.linalg.norm(mesh[grasp, :2] + move - mesh[anchor, :2])
    assert after - before >= 0.5 * np.linalg.norm(move)  # pulls away, never pushes together
    arms = KinematicArms([-0.3, 0.0], [0.3, 0.0])
    script = plan_restore(geometry, mesh, wrinkle, arms.state(), config)
    start, _ = script.path(0.0)
    end, _ = script.path(1.0)
    moved = np.linalg.norm(end - start, axis=1)
    assert sorted(moved) == pytest.approx([0.0, np.linalg.norm(move)])  # the anchor stays


def test_flatten_grasps_stay_clear_of_raised_fabric(geometry, template):
    config = ExpertConfig()
    local, _ = ridge(template.vertices)
    wrinkle = find_wrinkles(geometry, local)[0]
    a, b = flatten_grasps(geometry, local, wrinkle, config)
    raised = local[local[:, 2] > config.height_tolerance, :2]
    for grasp in (a, b):
        assert np.linalg.norm(raised - local[grasp, :2], axis=1).min() >= config.grasp_margin


def test_once_nearly_flat_a_far_panel_is_aligned_before_the_last_small_wrinkle(template):
    local, _ = ridge(template.vertices, height=0.008, width=0.004, centre_y=0.1)
    target = target_mesh(template, 0.0, 0.0, 0.0)
    expert = ScriptedExpert(template)
    arms = KinematicArms([-0.3, 0.0], [0.3, 0.0])
    assert flatness(local) >= expert.config.align_flatness
    near = expert.plan(local, target, arms.state())
    assert near.label.startswith("flatten")  # aligned already: flatten the rest
    far = place_mesh(local, 0.15, 0.0, 0.0)
    assert ScriptedExpert(template).plan(far, target, arms.state()).label.startswith("align")
