import numpy as np
import pytest
import shapely

from control.grasp_points import (
    GraspPointConfig,
    GraspPointError,
    PadTransferConfig,
    choose_grasp_points,
    pad_transfer,
)
from hardware.interfaces import ArmState, DualArmState
from perception.metrics import footprint, place_mesh

PADS = np.array([[-0.3, 0.0], [0.3, 0.0]])


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_points_are_the_farthest_pair_inside_the_margin_and_turn_with_the_panel(template, yaw):
    vertices = place_mesh(template.vertices, 0.05, -0.03, yaw)
    points = choose_grasp_points(vertices, template.faces, PADS, GraspPointConfig(margin_m=0.05))
    outline = footprint(vertices, template.faces)
    inner = shapely.buffer(outline, -0.05)
    for point in points.as_array():
        assert outline.contains(shapely.Point(point))
        assert shapely.distance(shapely.Point(point), outline.exterior) >= 0.05 - 1e-9
    xy = vertices[:, :2]
    inside = xy[shapely.contains_xy(inner, xy[:, 0], xy[:, 1])]
    farthest = max(np.linalg.norm(inside - p, axis=1).max() for p in inside)
    assert points.separation == pytest.approx(farthest)
    unturned = choose_grasp_points(template.vertices, template.faces, PADS)
    assert points.separation == pytest.approx(unturned.separation, abs=0.02)


def test_a_long_panel_is_grasped_near_both_ends(rectangle):
    points = choose_grasp_points(rectangle.vertices, rectangle.faces, PADS)
    assert points.separation > 0.3 - 0.02  # 0.4 m x 0.3 m, 0.05 m margin: chord <= 0.36 m
    assert abs(points.left[0] - points.right[0]) > 0.2  # along the long side


def test_each_pad_takes_the_nearer_end(template):
    vertices = template.vertices
    points = choose_grasp_points(vertices, template.faces, np.array([[0.0, -0.4], [0.0, 0.4]]))
    assert points.left[1] < 0 < points.right[1]
    swapped = choose_grasp_points(vertices, template.faces, np.array([[0.0, 0.4], [0.0, -0.4]]))
    np.testing.assert_array_equal(swapped.left, points.right)
    np.testing.assert_array_equal(swapped.right, points.left)


def test_points_outside_the_workspace_are_excluded(template):
    vertices = template.vertices
    full = choose_grasp_points(vertices, template.faces, PADS)
    workspace = (-1.0, 1.0, -0.1, 1.0)  # cuts off the hem end below y = -0.1
    cut = choose_grasp_points(vertices, template.faces, PADS, GraspPointConfig(workspace=workspace))
    assert min(full.left[1], full.right[1]) < -0.1
    assert min(cut.left[1], cut.right[1]) >= -0.1
    assert cut.separation < full.separation


def test_points_near_earlier_grasps_are_avoided(template):
    first = choose_grasp_points(template.vertices, template.faces, PADS)
    avoid = first.as_array()
    second = choose_grasp_points(template.vertices, template.faces, PADS, None, avoid, 0.05)
    gaps = np.linalg.norm(second.as_array()[:, None] - avoid[None], axis=2)
    assert gaps.min() >= 0.05
    close = choose_grasp_points(template.vertices, template.faces, PADS, None, avoid, 0.0)
    np.testing.assert_array_equal(close.as_array(), avoid)  # a zero radius avoids nothing
    with pytest.raises(GraspPointError, match="points to avoid"):
        choose_grasp_points(template.vertices, template.faces, PADS, None, avoid, 2.0)


def test_no_points_when_the_margin_or_the_separation_cannot_be_met(template):
    with pytest.raises(GraspPointError, match="inside"):
        choose_grasp_points(template.vertices, template.faces, PADS, GraspPointConfig(margin_m=0.3))
    with pytest.raises(GraspPointError, match="apart"):
        choose_grasp_points(
            template.vertices, template.faces, PADS, GraspPointConfig(min_separation_m=1.0)
        )
    with pytest.raises(ValueError, match="workspace"):
        GraspPointConfig(workspace=(1.0, 0.0, 0.0, 1.0))


def state(left_xy, right_xy, left_fz=0.0, right_fz=0.0):
    return DualArmState(
        ArmState([*left_xy, 0.05], force=[0, 0, left_fz]),
        ArmState([*right_xy, 0.05], force=[0, 0, right_fz]),
    )


GOALS = np.array([[-0.1, 0.2], [0.1, -0.2]])
CONFIG = PadTransferConfig(gain=2.0, max_speed=0.08, position_tolerance_m=0.005)


def test_touching_pads_lift_in_place_before_moving():
    step = pad_transfer(state((-0.3, 0), (0.3, 0), left_fz=3.0), GOALS, CONFIG, press=True)
    assert step.stage == "lift"
    np.testing.assert_array_equal(step.command.as_vector(), np.zeros(8))


def test_pads_in_the_air_move_towards_their_goals_within_the_speed_limit():
    start = state((-0.3, 0.0), (0.095, -0.2))
    step = pad_transfer(start, GOALS, CONFIG, press=True)
    assert step.stage == "move"
    left, right = step.command.left, step.command.right
    assert left.fz == right.fz == 0.0
    assert np.hypot(left.vx, left.vy) == pytest.approx(0.08)  # saturated
    direction = (GOALS[0] - [-0.3, 0.0]) / np.linalg.norm(GOALS[0] - [-0.3, 0.0])
    np.testing.assert_allclose([left.vx, left.vy], 0.08 * direction)
    np.testing.assert_allclose([right.vx, right.vy], [2.0 * 0.005, 0.0])  # proportional


def test_pads_press_on_arrival_and_keep_pressing_within_twice_the_tolerance():
    arrived = state(GOALS[0] + [0.004, 0], GOALS[1])
    step = pad_transfer(arrived, GOALS, CONFIG, press=True)
    assert step.stage == "press"
    assert step.command.left.fz == step.command.right.fz == CONFIG.press_force_n
    pressing = state(GOALS[0] + [0.008, 0], GOALS[1], 3.0, 3.0)
    assert pad_transfer(pressing, GOALS, CONFIG, press=True).stage == "press"
    slipped = state(GOALS[0] + [0.011, 0], GOALS[1], 3.0, 3.0)
    assert pad_transfer(slipped, GOALS, CONFIG, press=True).stage == "lift"


def test_without_pressing_the_pads_hover_on_arrival():
    step = pad_transfer(state(GOALS[0], GOALS[1], 1.0, 0.0), GOALS, CONFIG, press=False)
    assert step.stage == "arrived"
    assert step.command.left.fz == step.command.right.fz == 0.0


def test_transfer_config_validation():
    with pytest.raises(ValueError, match="press_force_n"):
        PadTransferConfig(press_force_n=0.2, contact_force_n=0.5)
    with pytest.raises(ValueError, match="max_speed"):
        PadTransferConfig(max_speed=0.0)
