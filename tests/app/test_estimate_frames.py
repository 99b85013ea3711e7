"""`rtff estimate --frames`: replaying a run's recorded estimator calls reproduces its estimates."""

import json
import re
from dataclasses import replace

import numpy as np
import pytest

from app.cli import main
from app.config import RecordingConfig, RunConfig, TaskConfig
from app.config_files import load_config
from app.demonstrations import DemoCollectionConfig, collect_demos
from app.frame_replay import ESTIMATES_FILE, SUMMARY_FILE, build_estimator, replay
from app.run_episode import run_episode
from hardware.recorded import open_recording
from hardware.recorded.rrd import RrdFrames

SHORT = 0.3  # sim seconds: three calls of the learned estimator at 10 Hz


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A short run of the default (learned) estimator, recorded with its frames."""
    path = tmp_path_factory.mktemp("run") / "episode.rrd"
    config = RunConfig(
        task=TaskConfig(seed=2, timeout_s=SHORT),
        recording=RecordingConfig(path=path, frames=True),
    )
    run_episode(config)
    return path


@pytest.fixture(scope="module")
def replayed(recording, tmp_path_factory):
    out = tmp_path_factory.mktemp("replay")
    record = out / "estimates.rrd"
    args = ["estimate", "--frames", str(recording), "--out", str(out), "--record", str(record)]
    assert main([*args, "--no-progress"]) == 0
    return out, record


class ChangedFrame:
    """A replay source whose call ``index`` has its depth raised by ``by_m`` over the image."""

    def __init__(self, source, index: int, by_m: float) -> None:
        self.source, self.index, self.by_m = source, index, by_m
        for name in ("path", "description", "config_text", "pad_radius_m", "seed"):
            setattr(self, name, getattr(source, name))
        self.holds_estimates = True

    def __len__(self) -> int:
        return len(self.source)

    def calls(self):
        for call in self.source.calls():
            if call.index == self.index:
                depth = call.frame.depth.copy()
                depth[depth > 0] -= np.float32(self.by_m)  # the panel lifted towards the camera
                call = replace(call, frame=replace(call.frame, depth=depth))
            yield call


def test_the_recording_holds_every_estimator_call_with_the_run_s_estimate(recording):
    source = RrdFrames(recording)
    calls = list(source.calls())
    assert [c.index for c in calls] == [0, 1, 2]
    assert [c.time_s for c in calls] == pytest.approx([0.0, 0.1, 0.2])
    for call in calls:
        assert call.frame.depth.shape == (480, 640) and call.frame.depth.dtype == np.float32
        assert call.frame.rgb.shape == (480, 640, 3)
        assert call.target.shape == (562, 3)
        assert call.run_estimate is not None and call.run_estimate.vertices.shape == (562, 3)
    assert source.pad_radius_m == pytest.approx(0.025)
    assert source.seed == 2


def test_replaying_the_frames_reproduces_the_run_s_estimates(replayed):
    out, _ = replayed
    estimates = np.load(out / ESTIMATES_FILE)
    assert estimates["vertices"].shape == (3, 562, 3)
    np.testing.assert_array_equal(estimates["yielded"], estimates["run_yielded"])
    assert estimates["yielded"].all()
    np.testing.assert_allclose(estimates["vertices"], estimates["run_vertices"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(estimates["times_s"], [0.0, 0.1, 0.2], atol=1e-12)
    summary = json.loads((out / SUMMARY_FILE).read_text())
    assert summary["frames"] == 3 and summary["yielded"] == 3
    assert summary["comparison_with_run"]["yield_mismatches"] == 0
    assert summary["comparison_with_run"]["max_difference_m"] <= 1e-9
    assert summary["config"]["estimator"]["type"] == "learned"
    assert summary["mean_seconds_per_frame"] > 0


def test_a_changed_frame_gives_another_estimate(recording):
    source = RrdFrames(recording)
    estimator = build_estimator(load_config(), source)
    changed = replay(ChangedFrame(source, index=1, by_m=0.02), estimator, progress=False)
    comparison = changed.comparison()
    assert comparison["compared_calls"] == 3
    assert comparison["max_difference_m"] > 1e-3  # the lifted frame's estimate moved
    first = np.linalg.norm(changed.vertices[0] - changed.run_vertices[0], axis=1).max()
    assert first <= 1e-9  # the unchanged frames still agree


def test_the_replay_s_recording_holds_the_estimates_and_its_config(replayed):
    import rerun.dataframe

    _, record = replayed
    recording = rerun.dataframe.load_recording(record)
    columns = {c.name for c in recording.schema().component_columns()}
    for column in (
        "/world/estimate:Mesh3D:vertex_positions",
        "/world/run_estimate:Mesh3D:vertex_positions",
        "/world/target:Mesh3D:vertex_positions",
        "/world/camera/depth:DepthImage:buffer",
        "/plots/difference_mm/max:Scalars:scalars",
        "/config:TextDocument:text",
    ):
        assert column in columns
    view = recording.view(index="sim_time", contents="/plots/difference_mm/**")
    values = view.select().read_all().column("/plots/difference_mm/max:Scalars:scalars")
    assert [v.as_py()[0] for v in values] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A one-episode demonstration dataset: a 160 x 120 camera, depth stored at full size."""
    run = load_config(overrides=[("estimator.type", "oracle")])
    camera = replace(run.cell.camera, width=160, height=120)
    run = replace(run, cell=replace(run.cell, camera=camera))
    config = DemoCollectionConfig(run=run, episodes=1, timeout_s=0.3)
    config = replace(config, depth=replace(config.depth, factor=1))
    out = tmp_path_factory.mktemp("demos") / "demos"
    collect_demos(out, config, progress=False)
    return out


def test_a_dataset_s_depth_frames_replay_through_the_estimator(dataset, tmp_path):
    assert estimate(dataset, tmp_path) == 0
    estimates = np.load(tmp_path / ESTIMATES_FILE)
    np.testing.assert_allclose(estimates["times_s"], np.arange(6) / 20, atol=1e-12)
    assert "run_vertices" not in estimates
    assert estimates["yielded"].any()
    summary = json.loads((tmp_path / SUMMARY_FILE).read_text())
    assert summary["source"]["kind"] == "LeRobot dataset episode 0"
    assert summary["comparison_with_run"] is None


def test_an_oracle_run_is_replayed_with_the_learned_estimator(dataset, tmp_path, capsys):
    source = open_recording(dataset)
    assert json.loads(source.config_text)["estimator"]["type"] == "oracle"
    assert estimate(dataset, tmp_path) == 0
    assert "estimator       learned" in capsys.readouterr().out


def one_line_error(capsys) -> str:
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and error.startswith("rtff: error: ")
    return error


def estimate(frames, out) -> int:
    return main(["estimate", "--frames", str(frames), "--out", str(out), "--no-progress"])


def test_a_missing_file_or_one_of_another_kind_is_one_line(tmp_path, capsys):
    assert estimate(tmp_path / "missing.rrd", tmp_path / "out") == 2
    assert re.search(r"recording .*missing.rrd does not exist", one_line_error(capsys))
    (tmp_path / "text.rrd").write_text("not a recording")
    assert estimate(tmp_path / "text.rrd", tmp_path / "out") == 2
    assert "text.rrd is not a rerun recording (.rrd)" in one_line_error(capsys)
    (tmp_path / "folder").mkdir()
    assert estimate(tmp_path / "folder", tmp_path / "out") == 2
    assert "is not an rtff demonstration dataset" in one_line_error(capsys)


def test_a_recording_made_without_frames_says_how_to_re_record(tmp_path, capsys):
    path = tmp_path / "plain.rrd"
    config = load_config(overrides=[("estimator.type", "oracle"), ("task.timeout_s", 0.1)])
    run_episode(replace(config, recording=RecordingConfig(path=path)))
    assert estimate(path, tmp_path / "out") == 2
    error = one_line_error(capsys)
    assert "holds no estimator inputs" in error
    assert f"rtff run --record {path} --record-frames" in error


def test_a_dataset_episode_that_is_not_there_is_one_line(dataset, tmp_path, capsys):
    args = ["estimate", "--frames", str(dataset), "--episode", "3", "--out", str(tmp_path)]
    assert main(args) == 2
    assert "has no episode 3 (it has 1: 0 to 0)" in one_line_error(capsys)


def test_an_unusable_estimator_is_one_line(recording, tmp_path, capsys):
    out = str(tmp_path / "out")
    oracle = ["--set", "estimator.type=oracle"]
    assert main(["estimate", "--frames", str(recording), "--out", out, *oracle]) == 2
    assert "needs the ground truth of a simulated cell" in one_line_error(capsys)
    missing = str(tmp_path / "none.safetensors")
    assert (
        main(["estimate", "--frames", str(recording), "--out", out, "--checkpoint", missing]) == 2
    )
    assert "does not exist on this machine; give the checkpoint" in one_line_error(capsys)
