"""Tracking the panel through the pads' grasp."""

import numpy as np
import pytest

from hardware.interfaces import ArmState, DualArmState
from perception.estimator import FabricEstimate
from perception.grasp_tracking import (
    GraspTracker,
    GraspTrackingConfig,
    grasped_pads,
    moved_with_pads,
)

FRAME = None  # the fake measurements ignore the frame


def arms(left_xy, right_xy, fz: float) -> DualArmState:
    def arm(xy):
        return ArmState([*xy, 0.0], force=[0.0, 0.0, fz])

    return DualArmState(arm(left_xy), arm(right_xy))


def turned(points: np.ndarray, degrees: float, about=(0.0, 0.0), shift=(0.0, 0.0)) -> np.ndarray:
    angle = np.radians(degrees)
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    moved = np.array(points, dtype=float)
    moved[..., :2] = (moved[..., :2] - about) @ rotation.T + about + shift
    return moved


class Measurements:
    """A fake estimator: hands out the meshes it is given, in turn."""

    def __init__(self, meshes) -> None:
        self.meshes = list(meshes)
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def estimate(self, frame, arms, time, target):
        return FabricEstimate.from_vertices(self.meshes.pop(0), target, time)


@pytest.fixture
def panel(rectangle) -> np.ndarray:
    return rectangle.vertices


def test_the_mesh_moves_with_the_pads_as_one_rigid_body(panel):
    before = np.array([[-0.1, 0.0], [0.1, 0.0]])
    after = turned(before, 20.0, about=(0.0, 0.0), shift=(0.03, -0.02))
    expected = turned(panel, 20.0, about=(0.0, 0.0), shift=(0.03, -0.02))
    np.testing.assert_allclose(moved_with_pads(panel, before, after), expected, atol=1e-12)
    np.testing.assert_array_equal(moved_with_pads(panel, before, before)[:, 2], panel[:, 2])


def test_a_grasp_needs_both_pads_at_the_force(panel):
    assert grasped_pads(arms((-0.1, 0), (0.1, 0), 2.5), 2.0).tolist() == [[-0.1, 0], [0.1, 0]]
    one_off = DualArmState(ArmState([0, 0, 0], force=[0, 0, 3.0]), ArmState([1, 0, 0]))
    assert grasped_pads(one_off, 2.0) is None
    assert grasped_pads(arms((-0.1, 0), (0.1, 0), 1.9), 2.0) is None


@pytest.mark.parametrize("gain", [0.0, 0.05, 1.0])
def test_under_a_grasp_the_estimate_follows_the_pads_and_takes_gain_of_the_measurement(panel, gain):
    start = np.array([[-0.1, 0.0], [0.1, 0.0]])
    moved = turned(start, 5.0, shift=(0.02, 0.0))
    biased = turned(panel, 5.0, shift=(0.02, 0.0)) + [0.0, 0.03, 0.0]  # the camera drifts 3 cm
    tracker = GraspTracker(
        Measurements([panel, biased]), GraspTrackingConfig(measurement_gain=gain)
    )
    first = tracker.estimate(FRAME, arms(*start, fz=3.0), 0.0, panel)
    np.testing.assert_array_equal(first.vertices, panel)  # nothing to track from yet
    second = tracker.estimate(FRAME, arms(*moved, fz=3.0), 0.1, panel)
    predicted = turned(panel, 5.0, shift=(0.02, 0.0))
    np.testing.assert_allclose(second.vertices, predicted + gain * (biased - predicted))
    assert second.timestamp == 0.1
    assert second.mean_error_norm == pytest.approx(
        np.linalg.norm((second.vertices - panel).mean(0))
    )


def test_without_a_grasp_the_measurement_passes_unchanged(panel):
    shifted = panel + [0.05, 0.0, 0.0]
    tracker = GraspTracker(Measurements([panel, shifted]))
    tracker.estimate(FRAME, arms((-0.1, 0), (0.1, 0), 3.0), 0.0, panel)
    released = tracker.estimate(FRAME, arms((-0.1, 0), (0.2, 0), 0.0), 0.1, panel)
    np.testing.assert_array_equal(released.vertices, shifted)


def test_a_new_grasp_starts_from_the_measurement_and_reset_forgets(panel):
    later = panel + [0.0, 0.01, 0.0]
    inner = Measurements([panel, later, later])
    tracker = GraspTracker(inner, GraspTrackingConfig(measurement_gain=0.0))
    tracker.estimate(FRAME, arms((-0.1, 0), (0.1, 0), 0.0), 0.0, panel)  # not grasped yet
    grasped = tracker.estimate(FRAME, arms((-0.1, 0), (0.1, 0), 3.0), 0.1, panel)
    np.testing.assert_array_equal(grasped.vertices, later)
    tracker.reset()
    assert inner.resets == 1
    after_reset = tracker.estimate(FRAME, arms((-0.1, 0), (0.1, 0), 3.0), 0.2, panel)
    np.testing.assert_array_equal(after_reset.vertices, later)


def test_pads_that_change_their_distance_or_a_wrinkled_panel_are_not_tracked(panel):
    shifted = panel + [0.0, 0.02, 0.0]
    apart = GraspTracker(Measurements([panel, shifted]), GraspTrackingConfig(measurement_gain=0))
    apart.estimate(FRAME, arms((-0.1, 0), (0.1, 0), 3.0), 0.0, panel)
    stretched = apart.estimate(FRAME, arms((-0.1, 0), (0.106, 0), 3.0), 0.1, panel)
    np.testing.assert_array_equal(stretched.vertices, shifted)  # 6 mm more than 5 mm apart

    wrinkled = panel + [0.0, 0.0, 0.0]
    wrinkled[::2, 2] = 0.03
    config = GraspTrackingConfig(measurement_gain=0)
    flat_check = GraspTracker(Measurements([wrinkled, shifted]), config)
    first = flat_check.estimate(FRAME, arms((-0.1, 0), (0.1, 0), 3.0), 0.0, panel)
    assert first.flatness < config.min_flatness
    held = flat_check.estimate(FRAME, arms((-0.1, 0), (0.1, 0), 3.0), 0.1, panel)
    np.testing.assert_array_equal(held.vertices, shifted)


def test_no_measurement_yields_nothing(panel):
    class Nothing(Measurements):
        def estimate(self, frame, arms, time, target):
            return None

    assert GraspTracker(Nothing([])).estimate(FRAME, arms((0, 0), (1, 0), 3.0), 0.0, panel) is None


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("grasp_force_n", 0.0),
        ("measurement_gain", 1.5),
        ("grasp_force_n", np.nan),
        ("min_flatness", -0.1),
        ("max_span_change_m", -1.0),
    ],
)
def test_bad_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        GraspTrackingConfig(**{field: value})
