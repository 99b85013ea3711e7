"""Tests of the learned estimator (segmentation -> cloud -> D^SEG -> MeshGAT -> refinement)."""

from dataclasses import asdict, replace

import numpy as np
import pytest
import torch
from perception_fixtures import Pad, render
from threadpoolctl import threadpool_info

from hardware.interfaces import ArmState, CameraIntrinsics, DualArmState
from perception.estimator import FabricEstimate, FabricStateEstimator
from perception.gat import CheckpointError, MeshGAT, MeshGATConfig, save_checkpoint
from perception.learned_estimator import STAGES, LearnedEstimator, load_learned_estimator
from perception.learned_estimator_config import LearnedEstimatorConfig
from perception.metrics import place_mesh
from perception.rasterize import RasterConfig
from perception.refine import RefineConfig
from perception.segmentation import GeometricSegmenter

RASTER = RasterConfig(resolution=32, extent_m=0.8)
TINY = MeshGATConfig(
    image_size=32,
    encoder_width=4,
    global_features=8,
    local_features=8,
    hidden=4,
    heads=2,
    layers=1,
    iterations=1,
)
CENTRE = np.array([0.05, -0.03])
PAD = Pad(0.12, 0.05)
ARMS = DualArmState(ArmState([PAD.x, PAD.y, PAD.top]), ArmState([5.0, 0.0, 0.3]))


@pytest.fixture(scope="module")
def frame(rectangle):
    frame, _ = render(rectangle.outline + CENTRE, pads=[PAD])
    return replace(frame, timestamp=1.25)


@pytest.fixture(scope="module")
def checkpoint(rectangle, tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "gat.safetensors"
    return save_checkpoint(path, MeshGAT(rectangle, TINY), {"raster": asdict(RASTER)})


def test_the_estimator_implements_the_interface_and_estimates_in_the_world_frame(
    rectangle, frame, checkpoint
):
    target = place_mesh(rectangle.vertices, 0.0, 0.0, 0.0)
    estimator = load_learned_estimator(checkpoint, rectangle)
    assert isinstance(estimator, FabricStateEstimator)
    estimate = estimator.estimate(frame, ARMS, time=2.0, target=target)
    assert isinstance(estimate, FabricEstimate) and estimate.is_finite()
    assert estimate.vertices.shape == (rectangle.n_vertices, 3)
    assert estimate.timestamp == 1.25
    # an untrained model predicts the flat template about the cloud's centroid: the fabric's
    # centre, shifted a little away from the pad that hides part of it
    centroid = estimate.vertices[:, :2].mean(axis=0)
    assert np.linalg.norm(centroid - CENTRE) < 0.03
    np.testing.assert_allclose(estimate.mean_error, (estimate.vertices - target).mean(axis=0))
    assert 0.0 < estimate.occlusion_fraction < 0.5
    times = estimator.last_times
    assert all(getattr(times, stage) > 0.0 for stage in STAGES)
    assert times.total == pytest.approx(sum(getattr(times, s) for s in STAGES))


def test_refinement_pulls_the_mesh_towards_the_observed_points(rectangle, frame, checkpoint):
    target = rectangle.vertices
    plain = load_learned_estimator(
        checkpoint,
        rectangle,
        config=LearnedEstimatorConfig(refine=RefineConfig(steps=0), registration=None),
    )
    refined = load_learned_estimator(
        checkpoint,
        rectangle,
        config=LearnedEstimatorConfig(refine=RefineConfig(steps=20), registration=None),
    )
    a, b = plain.estimate(frame, ARMS, 0.0, target), refined.estimate(frame, ARMS, 0.0, target)
    assert plain.last_times.refinement < refined.last_times.refinement
    assert not np.allclose(a.vertices, b.vertices)


def test_a_frame_without_fabric_yields_no_estimate(rectangle, checkpoint):
    empty, _ = render(np.array([[5.0, 5.0], [5.1, 5.0], [5.1, 5.1]]))
    estimator = load_learned_estimator(checkpoint, rectangle)
    assert estimator.estimate(empty, ARMS, 0.0, rectangle.vertices) is None


def test_missing_corrupt_and_mismatched_checkpoints_raise_clear_errors(
    rectangle, template, checkpoint, tmp_path
):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_learned_estimator(tmp_path / "missing.safetensors", rectangle)
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_learned_estimator(corrupt, rectangle)
    with pytest.raises(CheckpointError, match="trained for the panel .rectangle"):
        load_learned_estimator(checkpoint, template)


def test_inconsistent_parts_are_refused(rectangle, frame):
    model = MeshGAT(rectangle, TINY)
    with pytest.raises(ValueError, match="target"):
        LearnedEstimator(model, rectangle, RASTER).estimate(frame, ARMS, 0.0, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="does not match"):
        LearnedEstimator(model, rectangle, RasterConfig(resolution=64))
    with pytest.raises(ValueError, match="pad_radius_m"):
        LearnedEstimatorConfig(pad_radius_m=-1.0)


class _ThreadRecordingSegmenter:
    """Segments like the default one and records the thread settings it ran under."""

    def __init__(self):
        self.inner = GeometricSegmenter()
        self.seen = []

    def segment(self, frame, arms=()):
        blas = [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]
        self.seen.append((torch.get_num_threads(), blas))
        return self.inner.segment(frame, arms)


@pytest.mark.parametrize(("blas", "torch_threads"), [(1, 2), (2, 1)])
def test_blas_and_torch_are_held_to_the_configured_threads_and_restored(
    rectangle, frame, checkpoint, blas, torch_threads
):
    segmenter = _ThreadRecordingSegmenter()
    config = LearnedEstimatorConfig(blas_threads=blas, torch_threads=torch_threads)
    estimator = load_learned_estimator(checkpoint, rectangle, segmenter, config)
    before = torch.get_num_threads(), threadpool_info()
    torch.set_num_threads(3)
    try:
        assert estimator.estimate(frame, ARMS, 0.0, rectangle.vertices) is not None
        assert torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(before[0])
    seen_torch, seen_blas = segmenter.seen[0]
    assert seen_torch == torch_threads and seen_blas and all(1 <= n <= blas for n in seen_blas)
    assert threadpool_info() == before[1]


def test_thread_settings_are_validated():
    with pytest.raises(ValueError, match="blas_threads"):
        LearnedEstimatorConfig(blas_threads=0)
    with pytest.raises(ValueError, match="torch_threads"):
        LearnedEstimatorConfig(torch_threads=0)


def test_the_config_wraps_the_estimator_in_a_grasp_tracker_only_when_asked(rectangle, checkpoint):
    from perception.estimator import EstimatorContext
    from perception.grasp_tracking import GraspTracker, GraspTrackingConfig

    context = EstimatorContext(rectangle, 0.04, seed=0)
    plain = LearnedEstimatorConfig(checkpoint=checkpoint).build(context)
    tracking = GraspTrackingConfig(measurement_gain=0.2)
    tracked = LearnedEstimatorConfig(checkpoint=checkpoint, tracking=tracking).build(context)
    assert not isinstance(plain, GraspTracker)
    assert isinstance(tracked, GraspTracker) and tracked.config == tracking


def test_a_flat_panel_s_estimate_is_the_registered_template_unless_registration_is_off(
    rectangle, checkpoint
):
    truth = place_mesh(rectangle.vertices, *CENTRE, 0.35)
    camera = CameraIntrinsics.from_fov(640, 480, 70.0, 55.0)
    frame, _ = render(truth[rectangle.boundary, :2], pads=[PAD], intrinsics=camera)
    registered = load_learned_estimator(checkpoint, rectangle)
    method = load_learned_estimator(
        checkpoint, rectangle, config=LearnedEstimatorConfig(registration=None)
    )
    a = registered.estimate(frame, ARMS, 0.0, truth)
    b = method.estimate(frame, ARMS, 0.0, truth)
    assert registered.last_registration.accepted and method.last_registration is None
    assert np.linalg.norm(a.vertices - truth, axis=1).mean() < 0.001
    assert np.linalg.norm(b.vertices - truth, axis=1).mean() > 0.003
    assert a.mean_error_norm < 0.0005 < b.mean_error_norm
