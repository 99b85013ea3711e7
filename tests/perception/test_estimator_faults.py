"""Injected estimator faults: raising, garbage meshes, and the estimator choices that build them."""

import numpy as np
import pytest

from hardware.interfaces import ArmState, CameraIntrinsics, DualArmState, RgbdFrame
from perception.estimator import (
    EstimatorContext,
    FabricEstimate,
    FaultyEstimator,
    OracleConfig,
    OracleEstimator,
)
from perception.estimator_faults import EstimatorGarbage, EstimatorRaises, InjectedEstimatorError
from perception.metrics import flatness, mean_alignment_error, place_mesh

FRAME = RgbdFrame(
    np.zeros((3, 4, 3), np.uint8),
    np.zeros((3, 4), np.float32),
    CameraIntrinsics.from_fov(4, 3, 60.0, 45.0),
    np.eye(4),
)
AWAY = DualArmState(ArmState([-5.0, 0.0, 0.05]), ArmState([5.0, 0.0, 0.05]))


class Truth:
    """The template lying flat at the origin; counts how often it is read."""

    def __init__(self, template) -> None:
        self.vertices = np.array(template.vertices)
        self.calls = 0

    def __call__(self):
        self.calls += 1
        return self.vertices


@pytest.fixture
def target(template):
    return place_mesh(template.vertices, 0.05, -0.02, 0.1)


def faulty(template, *faults, seed=0):
    truth = Truth(template)
    return truth, FaultyEstimator(OracleEstimator(truth), faults, seed)


def test_outside_its_window_a_fault_changes_nothing(template, target):
    truth, estimator = faulty(template, EstimatorRaises(start_s=1.0, duration_s=0.5))
    clean = OracleEstimator(truth).estimate(FRAME, AWAY, 0.9, target)
    for time in (0.9, 1.5, 2.0):
        estimate = estimator.estimate(FRAME, AWAY, time, target)
        np.testing.assert_array_equal(estimate.vertices, clean.vertices)
        assert estimate.timestamp == time and estimate.is_finite()


def test_a_raise_fault_raises_without_asking_the_estimator(template, target):
    truth, estimator = faulty(template, EstimatorRaises(start_s=1.0))
    with pytest.raises(InjectedEstimatorError, match=r"injected estimator fault at t=1.20 s"):
        estimator.estimate(FRAME, AWAY, 1.2, target)
    assert truth.calls == 0


def test_nan_garbage_is_a_non_finite_estimate_of_the_same_time(template, target):
    _, estimator = faulty(template, EstimatorGarbage(start_s=0.0, values="nan"))
    estimate = estimator.estimate(FRAME, AWAY, 0.3, target)
    assert isinstance(estimate, FabricEstimate) and not estimate.is_finite()
    assert np.all(np.isnan(estimate.vertices)) and estimate.timestamp == 0.3


def test_random_garbage_is_a_finite_seeded_mesh_that_is_not_the_panel(template, target):
    fault = EstimatorGarbage(start_s=0.0, values="random")
    truth, estimator = faulty(template, fault, seed=4)
    estimate = estimator.estimate(FRAME, AWAY, 0.3, target)
    assert estimate.is_finite() and estimate.vertices.shape == truth.vertices.shape
    assert np.all(np.abs(estimate.vertices[:, :2]) <= 0.5) and np.all(estimate.vertices[:, 2] >= 0)
    assert np.max(np.linalg.norm(estimate.vertices - truth.vertices, axis=1)) > 0.1
    np.testing.assert_allclose(estimate.errors, estimate.vertices - target)
    np.testing.assert_allclose(estimate.mean_error, mean_alignment_error(estimate.vertices, target))
    assert estimate.flatness == flatness(estimate.vertices) < 0.5
    again = faulty(template, fault, seed=4)[1].estimate(FRAME, AWAY, 0.3, target)
    np.testing.assert_array_equal(again.vertices, estimate.vertices)  # seeded by (seed, time)
    later = estimator.estimate(FRAME, AWAY, 0.4, target)
    assert not np.array_equal(later.vertices, estimate.vertices)


def test_garbage_of_no_estimate_is_no_estimate(template, target):
    truth = Truth(template)
    dropping = OracleEstimator(truth, OracleConfig(latency_s=1.0))  # nothing old enough yet
    estimator = FaultyEstimator(dropping, [EstimatorGarbage(values="random")], seed=0)
    assert estimator.estimate(FRAME, AWAY, 0.2, target) is None


def test_the_oracle_choice_builds_its_faults_around_the_oracle(template):
    context = EstimatorContext(template, 0.04, seed=2, truth=Truth(template))
    assert isinstance(OracleConfig().build(context), OracleEstimator)
    faults = [EstimatorRaises(start_s=1.0), EstimatorGarbage(start_s=2.0)]
    built = OracleConfig(faults=faults).build(context)
    assert isinstance(built, FaultyEstimator) and isinstance(built.estimator, OracleEstimator)
    assert built.faults == tuple(faults) and built.seed == 2
