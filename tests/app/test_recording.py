"""The rerun recording: its blueprint, its entities, the estimator's frames and live streaming."""

import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.config import RecordingConfig, RunConfig, TaskConfig
from app.recording import EpisodeRecorder, RecordingEstimator
from app.run_episode import run_episode
from hardware.interfaces import CameraIntrinsics, DualArmState, RgbdFrame
from perception.estimator import FabricEstimate, OracleConfig

SHORT = 1.0  # sim seconds
RERUN = Path(sys.executable).with_name("rerun")
VIEW_ROW = re.compile(r"┆ \[(\w+)\]\s+┆ \[([^\]]+)\]\s+┆ \[([^\]]*)\]\s+│")

EXPECTED_VIEWS = {
    ("3D", "Table (top-down)", "world"),
    ("3D", "Depth in 3-D", "world"),
    ("2D", "Camera RGB", "world/camera/rgb"),
    ("2D", "Camera depth", "world/camera/depth"),
    ("TimeSeries", "‖ē‖ (mm)", "plots/error_mm"),
    ("TimeSeries", "Φ", "plots/flatness"),
    ("TimeSeries", "F_z (N)", "plots/force_n"),
    ("TextDocument", "Behaviour tree", "tree"),
    ("TextDocument", "Legend", "legend"),
    ("TextLog", "Phase", "episode"),
}


def short_run(recording: RecordingConfig) -> RunConfig:
    task = TaskConfig(seed=1, timeout_s=SHORT)
    return RunConfig(estimator=OracleConfig(), task=task, recording=recording)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("recording") / "episode.rrd"
    run_episode(short_run(replace(RecordingConfig(), path=path)))
    return path


def views(path: Path) -> set[tuple[str, str, str]]:
    """(class, name, origin) of every view in the recording's blueprints, read by rerun's tool."""
    printed = subprocess.run(
        [str(RERUN), "rrd", "print", "-vvv", str(path)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "Blueprint" in printed  # a blueprint store, beside the recording's
    return set(VIEW_ROW.findall(printed))


def columns(path: Path) -> str:
    import rerun.dataframe

    schema = rerun.dataframe.load_recording(path).schema()
    return "\n".join(str(c).split("\n")[0] for c in schema.component_columns())


def test_the_recording_carries_its_blueprint_with_every_view(recording):
    assert views(recording) >= EXPECTED_VIEWS


def test_the_recording_is_named_for_its_seed_and_variant(recording):
    import rerun.dataframe

    found = columns(recording)
    for name in ("seed", "variant", "estimator", "coarse_policy", "commit"):
        assert f"Column name: property:rtff:{name}" in found
    table = rerun.dataframe.load_recording(recording).view(index=None, contents="/__properties/**")
    row = table.select().read_all().to_pydict()
    assert row["property:RecordingInfo:name"] == [["rtff seed 1, Full (oracle estimator)"]]
    assert row["property:rtff:variant"] == [["Full (oracle estimator)"]]


def test_the_camera_pinholes_sit_under_its_pose_so_depth_projects(recording):
    found = columns(recording)
    for column in (
        "/world/camera:Transform3D:translation",
        "/world/camera/rgb:Pinhole:image_from_camera",
        "/world/camera/rgb:EncodedImage:blob",
        "/world/camera/depth:Pinhole:image_from_camera",
        "/world/camera/depth:DepthImage:buffer",
    ):
        assert f"Column name: {column}" in found
    assert "Column name: /depth:" not in found


def test_the_plots_are_in_display_units_with_named_series_and_thresholds(recording):
    import rerun.dataframe

    found = columns(recording)
    for entity in (
        "plots/error_mm/true",
        "plots/error_mm/estimate",
        "plots/error_mm/handoff",
        "plots/error_mm/converged",
        "plots/flatness/true",
        "plots/flatness/handoff",
        "plots/force_n/left",
        "plots/force_n/right",
        "plots/force_n/grasp",
    ):
        assert f"Column name: /{entity}:SeriesLines:names" in found
        assert f"Column name: /{entity}:Scalars:scalars" in found
    view = rerun.dataframe.load_recording(recording).view(index="sim_time", contents="/plots/**")
    table = view.select().read_all().to_pydict()
    handoff = [v[0] for v in table["/plots/error_mm/handoff:Scalars:scalars"] if v]
    true_error = [v[0] for v in table["/plots/error_mm/true:Scalars:scalars"] if v]
    assert set(handoff) == {50.0}  # the tree's ε_ē in mm
    assert 5.0 < true_error[0] < 500.0  # mm, not metres


def test_the_tree_view_uses_glyphs_the_viewers_font_has(recording):
    import rerun.dataframe

    view = rerun.dataframe.load_recording(recording).view(index="sim_time", contents="/tree/**")
    texts = [v[0] for v in view.select().read_all().to_pydict()["/tree/status:TextDocument:text"]]
    assert texts and all("Tasks (selector)" in text for text in texts)
    assert not any(set(text) & set("│├└─") for text in texts)
    assert "+-- " in texts[-1]


def test_a_recording_needs_a_file_or_a_viewer():
    with pytest.raises(ValueError, match="recording.path, recording.viewer"):
        EpisodeRecorder(RecordingConfig(), faces=[[0, 1, 2]], target=[[0, 0, 0]] * 3)


def test_a_viewer_value_that_is_not_spawn_or_a_rerun_url_is_refused():
    with pytest.raises(ValueError, match="viewer must be 'spawn' or a rerun URL"):
        RecordingConfig(viewer="localhost:9876")


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _stop(server: subprocess.Popen) -> None:
    """Ctrl-C the saving server (it writes what it received and exits); again if it is slow.

    In full test runs the server was seen still running 20 s after the first interrupt.
    """
    for _ in range(3):
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=15)
            return
        except subprocess.TimeoutExpired:
            continue
    server.kill()
    server.wait()


@pytest.mark.slow  # 20-45 s, most of it the saving server's shutdown
@pytest.mark.skipif(not RERUN.exists(), reason="the rerun executable is not beside this Python")
def test_a_run_streams_live_to_a_viewer_it_connects_to(tmp_path):
    port = _free_port()
    received = tmp_path / "received.rrd"
    server = subprocess.Popen(
        [str(RERUN), "--save", str(received), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:  # until the server listens
            with socket.socket() as probe:
                if probe.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        run_episode(short_run(replace(RecordingConfig(), viewer=url)))
    finally:
        _stop(server)
    assert views(received) >= EXPECTED_VIEWS
    assert "Column name: /world/true:Mesh3D:vertex_positions" in columns(received)


def test_a_viewer_that_cannot_be_reached_is_a_connection_error_and_the_file_is_written(tmp_path):
    path = tmp_path / "kept.rrd"
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    recorder = EpisodeRecorder(
        RecordingConfig(path=path, viewer=url), faces=[[0, 1, 2]], target=[[0, 0, 0]] * 3
    )
    with pytest.raises(ConnectionError, match="is a viewer running"):
        recorder.close()
    assert path.read_bytes()[:3] == b"RRF"


@pytest.fixture(scope="module")
def recording_with_frames(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("frames") / "episode.rrd"
    run_episode(short_run(replace(RecordingConfig(), path=path, frames=True)))
    return path


def test_a_recording_with_frames_keeps_the_episode_s_views_and_adds_the_estimator_calls(
    recording_with_frames,
):
    assert views(recording_with_frames) >= EXPECTED_VIEWS
    found = columns(recording_with_frames)
    for column in (
        "/world/camera/rgb:EncodedImage:blob",
        "/world/true:Mesh3D:vertex_positions",
        "/estimator/input/rgb:Image:buffer",
        "/estimator/input/depth:DepthImage:buffer",
        "/estimator/input:arms",
        "/estimator/target:target_vertices",
        "/estimator/output:estimate_vertices",
        "/estimator/context:pad_radius_m",
    ):
        assert f"Column name: {column}" in found


def test_only_the_estimator_s_entities_are_on_the_call_timeline(recording_with_frames):
    import rerun.dataframe

    recording = rerun.dataframe.load_recording(recording_with_frames)
    table = recording.view(index="estimator_call", contents="/**").select().read_all()
    temporal = {c.name for c in recording.schema().component_columns() if not c.is_static}
    logged = {
        name.split(":")[0]
        for name in table.column_names
        if name in temporal and table.column(name).null_count < table.num_rows
    }
    assert logged == {
        "/estimator/input",
        "/estimator/input/rgb",
        "/estimator/input/depth",
        "/estimator/target",
        "/estimator/output",
    }
    assert table.column("estimator_call").to_pylist() == list(range(round(SHORT * 10)))


def test_a_recording_without_frames_holds_no_estimator_calls(recording):
    assert "/estimator/" not in columns(recording)


class _Fixed:
    """An estimator that returns a fixed mesh on odd calls and nothing on even ones."""

    def __init__(self, target):
        self.target, self.calls = target, 0

    def reset(self):
        self.calls = 0

    def estimate(self, frame, arms, time, target):
        self.calls += 1
        if self.calls % 2:
            return None
        return FabricEstimate.from_vertices(self.target + 0.01, target, frame.timestamp)


def test_calls_logged_from_the_estimator_s_own_thread_keep_their_times(tmp_path):
    from hardware.recorded.rrd import RrdFrames

    target = np.zeros((3, 3))
    frame = RgbdFrame(
        rgb=np.full((4, 6, 3), 7, np.uint8),
        depth=np.linspace(0.5, 1.0, 24, dtype=np.float32).reshape(4, 6),
        intrinsics=CameraIntrinsics(6, 4, 5.0, 5.0, 2.5, 1.5),
        camera_to_world=np.eye(4),
        timestamp=0.0,
    )
    arms = DualArmState.from_vector(np.arange(24.0))
    path = tmp_path / "threaded.rrd"
    recorder = EpisodeRecorder(RecordingConfig(path=path), faces=[[0, 1, 2]], target=target)
    recorder.log_estimator_context(pad_radius_m=0.03, seed=4)
    estimator = RecordingEstimator(_Fixed(target), recorder)

    def work():
        for k in range(4):
            estimator.estimate(replace(frame, timestamp=0.25 * k), arms, 0.25 * k + 0.01, target)

    worker = threading.Thread(target=work)
    worker.start()
    worker.join()
    recorder.log_tick(1.0, frame, None, target, np.zeros((2, 3)), arms, "coarse", "", None, 0, 1)
    recorder.close()
    calls = list(RrdFrames(path).calls())
    assert [c.time_s for c in calls] == pytest.approx([0.01, 0.26, 0.51, 0.76])
    assert [c.frame.timestamp for c in calls] == pytest.approx([0.0, 0.25, 0.5, 0.75])
    assert [c.run_estimate.vertices is None for c in calls] == [True, False, True, False]
    np.testing.assert_array_equal(calls[1].run_estimate.vertices, target + 0.01)
    np.testing.assert_array_equal(calls[3].frame.rgb, frame.rgb)
    np.testing.assert_array_equal(calls[3].frame.depth, frame.depth)
    np.testing.assert_array_equal(calls[0].arms.as_vector(), np.arange(24.0))
