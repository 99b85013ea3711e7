"""The recorded-frames camera: an rtff recording's or a demonstration dataset's frames, in order."""

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from app.config import RecordingConfig
from app.config_files import load_config
from app.demonstrations import DemoCollectionConfig, collect_demos
from app.run_episode import run_episode
from control.policies.mact import features
from hardware.cell import CameraDriverConfig, CameraPose
from hardware.interfaces import RgbdCamera
from hardware.recorded import (
    EndOfRecordingError,
    RecordedCamera,
    RecordedCameraConfig,
    RecordingError,
    open_recording,
    schema,
)
from hardware.recorded import dataset as dataset_module
from hardware.sim.camera import CameraConfig as SimCameraConfig
from perception.pointcloud import pixel_rays


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A short oracle run (0.3 s: three estimator calls) recorded with its frames."""
    path = tmp_path_factory.mktemp("run") / "episode.rrd"
    config = load_config(overrides=[("estimator.type", "oracle"), ("task.timeout_s", 0.3)])
    run_episode(replace(config, recording=RecordingConfig(path=path, frames=True)))
    return path


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A one-episode demonstration dataset of a 160 x 120 camera, depth stored at 32 x 24."""
    run = load_config(overrides=[("estimator.type", "oracle")])
    run = replace(
        run, cell=replace(run.cell, camera=replace(run.cell.camera, width=160, height=120))
    )
    out = tmp_path_factory.mktemp("demos") / "demos"
    collect_demos(out, DemoCollectionConfig(run=run, episodes=1, timeout_s=0.3), progress=False)
    return out


def test_the_camera_reads_the_recorded_frames_in_order_then_ends(recording):
    camera = RecordedCameraConfig(path=recording).build()
    assert isinstance(camera, RgbdCamera)
    with camera:
        frames = [camera.read() for _ in range(3)]
        assert camera.last_call.index == 2
        assert camera.last_call.time_s == pytest.approx(0.2)
        with pytest.raises(EndOfRecordingError, match="all 3 frames were read"):
            camera.read()
    assert [f.timestamp for f in frames] == pytest.approx([0.0, 0.1, 0.2])
    assert not np.array_equal(frames[0].depth, frames[2].depth)  # the arms moved in between


def test_connecting_again_starts_from_the_first_frame(recording):
    camera = RecordedCamera(open_recording(recording))
    with pytest.raises(RecordingError, match="not connected"):
        camera.read()
    with camera:
        first = camera.read()
        camera.read()
    with camera:
        np.testing.assert_array_equal(camera.read().depth, first.depth)


def test_a_pose_in_the_config_replaces_the_recorded_one(recording):
    pose = CameraPose(position_m=(0.01, 0.02, 1.1), rotation_vector_rad=(np.pi, 0.0, 0.0))
    with RecordedCameraConfig(path=recording, pose=pose).build() as camera:
        np.testing.assert_allclose(camera.read().camera_to_world, pose.camera_to_world)
    with RecordedCameraConfig(path=recording).build() as camera:
        recorded_pose = camera.read().camera_to_world
    assert recorded_pose[2, 3] == pytest.approx(1.0)  # the simulated camera's height


def test_the_recorded_camera_is_a_registered_driver_a_config_can_name(recording):
    assert CameraDriverConfig.get_choice_class("recorded") is RecordedCameraConfig
    config = load_config(
        overrides=[
            ("cell.type", "can"),
            ("cell.camera", {"type": "recorded", "path": str(recording)}),
            ("estimator.type", "learned"),
        ]
    )
    assert isinstance(config.cell.camera, RecordedCameraConfig)
    assert config.cell.camera.path == recording
    with pytest.raises(ValueError, match="camera.path: name the recording"):
        RecordedCameraConfig().build()
    with pytest.raises(ValueError, match="episode must be an integer >= 0"):
        RecordedCameraConfig(path=recording, episode=-1)


def test_a_dataset_replays_its_stored_depth_with_its_states_and_targets(dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    stored = LeRobotDataset("local/rtff_demos", root=dataset).hf_dataset.with_format("numpy")[:]
    source = open_recording(dataset)
    calls = list(source.calls())
    assert len(source) == len(calls) == 6 and not source.holds_estimates
    for call, depth, state, target in zip(
        calls,
        stored[features.DEPTH],
        stored[features.STATE],
        stored[features.TARGET_ERROR],
        strict=True,
    ):
        assert call.frame.depth.shape == (24, 32)
        np.testing.assert_array_equal(call.frame.depth, depth[0])
        np.testing.assert_array_equal(call.arms.as_vector(), state.astype(float))
        np.testing.assert_array_equal(call.target, target[:, :3].astype(float))
        assert call.run_estimate is None
    assert [c.time_s for c in calls] == pytest.approx(np.arange(6) / 20)
    assert source.pad_radius_m == pytest.approx(0.025)


def test_a_dataset_s_intrinsics_are_the_camera_s_scaled_to_the_stored_depth(dataset):
    frame = next(open_recording(dataset).calls()).frame
    camera = SimCameraConfig(width=160, height=120)
    full = camera.intrinsics
    factor = 5
    # a stored pixel's ray is the mean of the rays of the block of pixels averaged into it
    blocks = pixel_rays(full).reshape(24, factor, 32, factor, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(pixel_rays(frame.intrinsics), blocks, atol=1e-12)
    np.testing.assert_allclose(frame.camera_to_world, camera.camera_to_world, atol=1e-12)


def _with_episode_camera(dataset, tmp_path, change):
    """A copy of ``dataset`` whose episode 0 camera metadata ``change`` edited in place."""
    copy = tmp_path / "demos"
    shutil.copytree(dataset, copy)
    lines = (copy / dataset_module.EPISODES_FILE).read_text().splitlines()
    episode = json.loads(lines[0])
    change(episode)
    lines[0] = json.dumps(episode)
    (copy / dataset_module.EPISODES_FILE).write_text("\n".join(lines) + "\n")
    return copy


def test_an_episode_records_its_camera_and_a_replay_uses_it(dataset, tmp_path):
    episode = json.loads((dataset / dataset_module.EPISODES_FILE).read_text().splitlines()[0])
    camera = SimCameraConfig(width=160, height=120)
    assert (episode["camera"]["width"], episode["camera"]["height"]) == (160, 120)
    assert episode["camera"]["fx"] == pytest.approx(camera.intrinsics.fx)
    np.testing.assert_allclose(episode["camera"]["camera_to_world"], camera.camera_to_world)

    def calibrated_elsewhere(line):
        line["camera"]["camera_to_world"][0][3] += 0.1
        line["camera"]["fx"] *= 1.1

    moved = next(
        open_recording(_with_episode_camera(dataset, tmp_path, calibrated_elsewhere)).calls()
    )
    assert moved.frame.camera_to_world[0, 3] == pytest.approx(camera.camera_to_world[0, 3] + 0.1)
    assert moved.frame.intrinsics.fx == pytest.approx(camera.intrinsics.fx * 1.1 / 5)


def test_a_dataset_without_episode_cameras_falls_back_on_its_simulated_camera(dataset, tmp_path):
    older = _with_episode_camera(dataset, tmp_path, lambda line: line.pop("camera"))
    frame = next(open_recording(older).calls()).frame
    camera = SimCameraConfig(width=160, height=120)
    np.testing.assert_allclose(frame.camera_to_world, camera.camera_to_world, atol=1e-12)
    assert frame.intrinsics.fx == pytest.approx(camera.intrinsics.fx / 5)


def test_the_dataset_reader_uses_the_demonstration_feature_names():
    assert dataset_module.DEPTH == features.DEPTH
    assert dataset_module.STATE == features.STATE
    assert dataset_module.TARGET_ERROR == features.TARGET_ERROR


def test_what_cannot_be_replayed_raises_a_recording_error(tmp_path, dataset):
    with pytest.raises(RecordingError, match="does not exist"):
        open_recording(tmp_path / "missing.rrd")
    with pytest.raises(RecordingError, match="dataset .* does not exist"):
        dataset_module.DatasetFrames(tmp_path / "missing")
    with pytest.raises(RecordingError, match="has no episode 1"):
        open_recording(dataset, episode=1)


def _rerun_file(path, application_id: str, context: dict | None = None):
    import rerun as rr

    stream = rr.RecordingStream(application_id)
    stream.set_sinks(rr.FileSink(str(path)))
    if context is not None:
        stream.log(schema.CONTEXT, rr.AnyValues(**context), static=True)
    stream.log("points", rr.Points3D([[0.0, 0.0, 0.0]]))
    stream.flush()
    stream.disconnect()
    return path


def test_a_rerun_recording_of_another_application_or_layout_is_refused(tmp_path):
    other = _rerun_file(tmp_path / "other.rrd", "someone_else")
    with pytest.raises(RecordingError, match="of 'someone_else', not an rtff recording"):
        open_recording(other)
    newer = _rerun_file(
        tmp_path / "newer.rrd",
        schema.APPLICATION_ID,
        {schema.CONTEXT_VERSION: schema.SCHEMA_VERSION + 1, schema.CONTEXT_PAD_RADIUS: 0.03},
    )
    with pytest.raises(RecordingError, match=f"layout {schema.SCHEMA_VERSION + 1}; this rtff"):
        open_recording(newer)
