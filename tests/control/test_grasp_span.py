import numpy as np
import pytest

from control.grasp_span import grasp_span
from control.safety_filter import SafetyFilter, SafetyFilterConfig
from hardware.interfaces import ArmCommand, ArmState, DualArmCommand, DualArmState
from perception.metrics import place_mesh


def test_span_is_the_rest_length_between_the_grasped_vertices(template):
    # the panel squeezed to 80 % along x: the fabric between two pads has 25 % slack
    squeezed = template.vertices * [0.8, 1.0, 1.0]
    a, b = template.keypoints["left_hem_corner"], template.keypoints["right_hem_corner"]
    pads = squeezed[[a, b], :2]
    closest, farthest = grasp_span(template, squeezed, pads, max_stretch=0.004, closest=0.1)
    assert closest == 0.1
    assert farthest == pytest.approx(0.400 + 0.004)


def test_span_follows_the_panel_pose(template):
    moved = place_mesh(template.vertices, 0.2, -0.1, 1.3)
    a, b = template.keypoints["neckline"], template.keypoints["hem_center"]
    rest = np.linalg.norm(template.vertices[a, :2] - template.vertices[b, :2])
    assert grasp_span(template, moved, moved[[a, b], :2], max_stretch=0.0)[1] == pytest.approx(rest)


def _grasping(left_x, right_x):
    left = ArmState([left_x, 0.0, 0.0], force=[0.0, 0.0, 4.0])
    right = ArmState([right_x, 0.0, 0.0], force=[0.0, 0.0, 4.0])
    return DualArmState(left, right)


def test_the_filter_lets_a_pull_reach_the_span_but_not_beyond():
    pull_apart = DualArmCommand(ArmCommand(vx=-0.05, fz=4.0), ArmCommand(vx=0.05, fz=4.0))
    default = SafetyFilter(SafetyFilterConfig())
    default.filter(pull_apart, _grasping(-0.1, 0.1))
    # the default band holds the pads near the distance at which the grasp began
    state = _grasping(-0.1 - 0.003, 0.1 + 0.003)
    blocked = default.filter(pull_apart, state)
    assert blocked.command.right.vx - blocked.command.left.vx < 0.1
    spanned = SafetyFilter(SafetyFilterConfig())
    spanned.filter(pull_apart, _grasping(-0.1, 0.1), grasp_span=(0.0, 0.3))
    free = spanned.filter(pull_apart, state, grasp_span=(0.0, 0.3))
    assert free.command.right.vx - free.command.left.vx == pytest.approx(0.1)
    at_limit = spanned.filter(pull_apart, _grasping(-0.15, 0.15), grasp_span=(0.0, 0.3))
    assert at_limit.command.right.vx - at_limit.command.left.vx <= 1e-7


def test_negative_stretch_is_rejected(template):
    with pytest.raises(ValueError, match="max_stretch must be >= 0"):
        grasp_span(template, template.vertices, np.zeros((2, 2)), max_stretch=-0.1)


def test_on_a_fold_the_span_uses_the_top_layer_the_pad_holds(template):
    # fold the strip x > 0.1 back over the panel: mirrored to x < 0.1, one layer (1 cm) up
    folded = template.vertices.copy()
    flap = folded[:, 0] > 0.1
    folded[flap, 0] = 0.2 - folded[flap, 0]
    folded[flap, 2] = 0.01
    a = template.keypoints["right_armhole"]  # on the flap
    b = int(np.argmin(np.linalg.norm(template.vertices[:, :2] - [-0.15, -0.1], axis=1)))
    below = np.flatnonzero(~flap)
    lower = below[np.argmin(np.linalg.norm(folded[below, :2] - folded[a, :2], axis=1))]
    # the pad sits over the flap vertex, but nearer (in the plane) to a vertex of the layer below
    pads = folded[[a, b], :2]
    pads[0] += 0.6 * (folded[lower, :2] - folded[a, :2])
    assert np.linalg.norm(pads[0] - folded[lower, :2]) < np.linalg.norm(pads[0] - folded[a, :2])
    rest = np.linalg.norm(template.vertices[a, :2] - template.vertices[b, :2])
    assert grasp_span(template, folded, pads, max_stretch=0.0)[1] == pytest.approx(rest)
