import numpy as np
import pytest

from hardware.interfaces import ArmState, CameraIntrinsics, DualArmState, RgbdFrame
from perception.estimator import (
    FabricEstimate,
    FabricStateEstimator,
    OracleConfig,
    OracleEstimator,
    occlusion_fraction,
)
from perception.metrics import flatness, mean_alignment_error, place_mesh, planar_pose_error

INTRINSICS = CameraIntrinsics.from_fov(4, 3, 60.0, 45.0)
FRAME = RgbdFrame(
    np.zeros((3, 4, 3), np.uint8), np.zeros((3, 4), np.float32), INTRINSICS, np.eye(4)
)
AWAY = DualArmState(ArmState([-5.0, 0.0, 0.05]), ArmState([5.0, 0.0, 0.05]))


class MovingTruth:
    """A panel that moves 1 mm along x per second of the (settable) time."""

    def __init__(self, template):
        self.template = template
        self.time = 0.0

    def __call__(self):
        return place_mesh(self.template.vertices, 0.001 * self.time, 0.0, 0.0)


@pytest.fixture
def target(template):
    return place_mesh(template.vertices, 0.05, -0.02, 0.1)


def ask(estimator, truth, time, target):
    truth.time = time
    return estimator.estimate(FRAME, AWAY, time, target)


def test_the_undegraded_oracle_reports_the_truth_and_its_derived_quantities(template, target):
    truth = MovingTruth(template)
    oracle = OracleEstimator(truth)
    assert isinstance(oracle, FabricStateEstimator)
    result = ask(oracle, truth, 2.0, target)
    true_mesh = truth()
    np.testing.assert_array_equal(result.vertices, true_mesh)
    np.testing.assert_allclose(result.errors, true_mesh - target)
    np.testing.assert_allclose(result.mean_error, mean_alignment_error(true_mesh, target))
    assert result.mean_error_norm == pytest.approx(np.linalg.norm(result.mean_error))
    assert result.flatness == flatness(true_mesh) == 1.0
    assert result.pose_error == planar_pose_error(true_mesh, target)
    assert result.occlusion_fraction == 0.0
    assert result.timestamp == 2.0 and result.age(2.25) == pytest.approx(0.25)
    assert result.is_finite()


def test_each_call_measures_against_its_target_and_against_re_measures(template, target):
    truth = MovingTruth(template)
    oracle = OracleEstimator(truth)
    other = place_mesh(template.vertices, -0.03, 0.01, -0.2)
    first, second = ask(oracle, truth, 1.0, target), ask(oracle, truth, 1.5, other)
    np.testing.assert_allclose(first.errors, first.vertices - target)
    np.testing.assert_allclose(second.errors, second.vertices - other)
    moved = first.against(other)
    direct = FabricEstimate.from_vertices(first.vertices, other, 1.0)
    np.testing.assert_array_equal(moved.vertices, first.vertices)
    np.testing.assert_allclose(moved.errors, direct.errors)
    np.testing.assert_allclose(moved.mean_error, direct.mean_error)
    assert moved.pose_error == direct.pose_error
    assert moved.flatness == first.flatness and moved.timestamp == first.timestamp
    assert moved.occlusion_fraction == first.occlusion_fraction


def test_noise_is_seeded_by_sim_time_not_by_call_history(template, target):
    config = OracleConfig(noise_std_m=0.002)
    first, second = (OracleEstimator(MovingTruth(template), config, seed=7) for _ in range(2))
    for t in (0.1, 0.2):
        ask(first, first.truth, t, target)
    a = ask(first, first.truth, 0.3, target)
    b = ask(second, second.truth, 0.3, target)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    noise = a.vertices - first.truth()
    assert np.std(noise) == pytest.approx(0.002, rel=0.1)
    c = ask(second, second.truth, 0.4, target)
    assert not np.allclose(c.vertices - second.truth(), noise)
    other_seed = OracleEstimator(MovingTruth(template), OracleConfig(0.002), seed=8)
    assert not np.allclose(ask(other_seed, other_seed.truth, 0.3, target).vertices, a.vertices)


def test_dropped_updates_come_at_the_configured_rate_and_repeat_exactly(template, target):
    config = OracleConfig(drop_probability=0.3)
    times = np.arange(400) * 0.1
    runs = []
    for _ in range(2):
        oracle = OracleEstimator(MovingTruth(template), config, seed=1)
        runs.append([ask(oracle, oracle.truth, t, target) is None for t in times])
    assert runs[0] == runs[1]
    assert np.mean(runs[0]) == pytest.approx(0.3, abs=0.06)


def test_latency_reports_the_observation_from_latency_seconds_ago(template, target):
    truth = MovingTruth(template)
    oracle = OracleEstimator(truth, OracleConfig(latency_s=0.2))
    assert ask(oracle, truth, 0.0, target) is None
    assert ask(oracle, truth, 0.1, target) is None
    late = ask(oracle, truth, 0.2, target)
    assert late.timestamp == pytest.approx(0.0)
    np.testing.assert_allclose(late.vertices, place_mesh(template.vertices, 0.0, 0.0, 0.0))
    later = ask(oracle, truth, 0.3, target)
    assert later.timestamp == pytest.approx(0.1)
    assert later.age(0.3) == pytest.approx(0.2)
    oracle.reset()
    assert ask(oracle, truth, 0.4, target) is None


def test_pads_over_the_panel_occlude_the_vertices_under_them(template, target):
    over = DualArmState(ArmState([-0.1, 0.0, 0.0]), ArmState([0.1, 0.0, 0.0]))
    fraction = occlusion_fraction(template.vertices, over, 0.04)
    pad_area = 2 * np.pi * 0.04**2
    assert fraction == pytest.approx(pad_area / template.area, rel=0.3)
    assert occlusion_fraction(template.vertices, AWAY, 0.04) == 0.0


def test_estimate_from_vertices_flags_non_finite_values(template, target):
    vertices = template.vertices.copy()
    vertices[3, 2] = np.nan
    assert not FabricEstimate.from_vertices(vertices, target, 0.0).is_finite()


def test_oracle_rejects_a_truth_of_another_shape_and_bad_configs(template, target):
    oracle = OracleEstimator(lambda: np.zeros((5, 3)))
    with pytest.raises(ValueError, match="shape"):
        oracle.estimate(FRAME, AWAY, 0.0, target)
    with pytest.raises(ValueError, match="drop_probability"):
        OracleConfig(drop_probability=1.0)
    with pytest.raises(ValueError, match="noise_std_m"):
        OracleConfig(noise_std_m=-0.1)
