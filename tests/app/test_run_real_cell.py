"""``rtff run`` on a real cell (``cell.type: can``): no ground truth, metrics on the estimate.

The controller emulator stands on the other side of python-can's ``virtual`` bus, as a robot's
controller would, and a camera driver registered here renders the emulator's world (under its
lock, stamped on the cell's clock), so the tree sees the panel its commands move. The cell itself
is the real :class:`~hardware.real.can.cell.CanCell`: it has no ground truth to read.
"""

import contextlib
import gc
import io
import json
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import pytest
import yaml

from app.cli import main
from app.commands.run import ProgressLine
from app.config import RunConfig
from app.config_files import encode
from app.run_episode import (
    ESTIMATED_SUMMARY_KEYS,
    EpisodeProgress,
    EstimatedEpisodeResult,
    TracePoint,
)
from control.impedance import ImpedanceConfig, ImpedanceController
from hardware.cell import CameraDriverConfig, CameraPose
from hardware.interfaces import RgbdCamera
from hardware.real.can.bridge import CanLinkConfig
from hardware.real.can.cell import CanCellConfig
from hardware.real.can.emulator import ControllerEmulator, EmulatorConfig
from hardware.recorded.rrd import RrdFrames
from hardware.sim.camera import SimCamera
from hardware.sim.cell import SimCellConfig
from hardware.sim.world import SimWorld

CONTROL_RATE_HZ = 20.0
TIMEOUT_S = 3.0  # of the cell's (wall) clock: the first estimate may take a second or two
WATCHDOG_S = 0.5
CONTROLLERS: dict[str, "EmulatedController"] = {}
"""The emulated controller behind each test channel, for the camera driver to find its world."""


@dataclass
class EmulatedController:
    """A simulated world run by the controller emulator on a virtual CAN channel."""

    channel: str
    world: SimWorld
    emulator: ControllerEmulator
    bus: can.BusABC


class _WorldScene:
    """The emulator's world, read under its lock, at the time of the clock the camera is given."""

    def __init__(self, controller: EmulatedController, clock) -> None:
        self._controller, self._clock = controller, clock

    @property
    def time(self) -> float:
        return self._clock()

    @property
    def revision(self) -> int:
        with self._controller.emulator.lock:
            return self._controller.world.scene.revision

    def meshes(self):
        with self._controller.emulator.lock:
            return self._controller.world.scene.meshes()

    def static_meshes(self):
        return self._controller.world.scene.static_meshes()


@CameraDriverConfig.register_subclass("test-emulator-camera")
@dataclass(frozen=True)
class EmulatorCameraConfig(CameraDriverConfig):
    """A camera driver for these tests: the simulated camera watching the emulator's world.

    Attributes:
        channel: the CAN channel of the emulated controller whose world it watches.
    """

    channel: str = ""

    def build(self, clock=time.monotonic) -> RgbdCamera:
        controller = CONTROLLERS[self.channel]
        world = controller.world
        return SimCamera(world.config.camera, _WorldScene(controller, clock), world.config.seed)


@contextlib.contextmanager
def emulated_controller(template) -> Iterator[EmulatedController]:
    """The controller emulator on a fresh virtual channel, its world a wrinkled panel (seed 0).

    Its watchdogs, and the link's, allow 0.5 s instead of 0.1 to 0.2 s: the test machine's cores
    are shared, and this test is about what a run reports, not how the link holds its timing.
    """
    channel = f"rtff-real-cell-{uuid.uuid4().hex[:12]}"
    laws = (ImpedanceController(ImpedanceConfig()), ImpedanceController(ImpedanceConfig()))
    world = SimWorld(SimCellConfig().world_config(CONTROL_RATE_HZ, seed=0), template, laws)
    world.arms.connect()
    world.step(world.config.physics.tick_s)  # compile the physics before any thread runs
    world.reset(seed=0)
    started = time.monotonic()
    bus = can.Bus(interface="virtual", channel=channel)
    watchdogs = EmulatorConfig(command_timeout_s=WATCHDOG_S, heartbeat_timeout_s=WATCHDOG_S)
    emulator = ControllerEmulator(world, bus, lambda: time.monotonic() - started, watchdogs)
    CONTROLLERS[channel] = EmulatedController(channel, world, emulator, bus)
    gc.collect()
    emulator.start()
    try:
        yield CONTROLLERS[channel]
    finally:
        emulator.stop()
        bus.shutdown()
        world.arms.disconnect()
        del CONTROLLERS[channel]


def real_cell_config(controller: EmulatedController) -> CanCellConfig:
    """A ``cell.type: can`` config on the controller's channel with its world's camera."""
    world = controller.world
    return CanCellConfig(
        can=CanLinkConfig(
            interface="virtual",
            channel=controller.channel,
            state_timeout_s=WATCHDOG_S,
            heartbeat_timeout_s=WATCHDOG_S,
        ),
        camera=EmulatorCameraConfig(
            pose=CameraPose.from_matrix(world.config.camera.camera_to_world),
            channel=controller.channel,
        ),
        pad_radius_m=world.config.physics.pad_radius_m,
    )


def write_cell_yaml(path: Path, controller: EmulatedController) -> Path:
    """A config file of the real cell, as a user would write ``my_cell.yaml``."""
    cell = encode(RunConfig(cell=real_cell_config(controller)))["cell"]
    path.write_text(yaml.safe_dump({"cell": cell}, sort_keys=False))
    return path


@dataclass(frozen=True)
class RealRun:
    """What ``rtff run --config my_cell.yaml --record-frames`` printed and wrote."""

    printed: str
    result: dict
    recording: Path
    commands_received: int
    pad_radius_m: float


@pytest.fixture(scope="module")
def real_run(template, tmp_path_factory) -> RealRun:
    folder = tmp_path_factory.mktemp("real_cell")
    out, record = folder / "run.json", folder / "real.rrd"
    with emulated_controller(template) as controller:
        config = write_cell_yaml(folder / "my_cell.yaml", controller)
        argv = ["run", "--config", str(config), "--timeout", str(TIMEOUT_S), "--json", str(out)]
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            assert main([*argv, "--record", str(record), "--record-frames"]) == 0
        return RealRun(
            printed.getvalue(),
            json.loads(out.read_text()),
            record,
            controller.emulator.stats.commands,
            controller.world.config.physics.pad_radius_m,
        )


def test_rtff_run_on_a_real_cell_ticks_commands_the_bus_and_measures_the_estimate(real_run):
    result = real_run.result
    assert tuple(result)[: len(ESTIMATED_SUMMARY_KEYS)] == ESTIMATED_SUMMARY_KEYS
    assert result["measured_on"] == "estimate"
    assert "iou" not in result and "failed" not in result  # they need the true mesh
    assert result["config"]["cell"]["type"] == "can"
    trace = result["trace"]
    assert len(trace["time_s"]) > 0 and result["time_s"] > 0.0
    assert result["ended_by"] in ("done", "safety", "timeout")
    assert (result["ended_by"] == "safety") == bool(result["safety_fault"])
    assert result["estimates_seen"] > 0  # the learned estimator saw the emulator's world
    estimated = [e for e in trace["mean_error_m"] if e is not None]
    assert result["terminal_error_m"] == estimated[-1] and 0.0 < estimated[-1] < 0.5
    assert result["initial_error_m"] == estimated[0]
    assert 0.0 <= result["terminal_flatness"] <= 1.0 and result["estimate_age_s"] >= 0.0
    assert real_run.commands_received > 0  # the tree's commands crossed the bus
    link = result["cell"]["link"]
    assert link["interface"] == "virtual" and link["frames_sent"] > 0 and link["round_trips"] > 0
    assert result["timing"]["periods"] > 0


def test_its_summary_says_the_numbers_are_estimated_without_ground_truth(real_run):
    printed = real_run.printed
    assert "measured on     the tree's estimate (no ground truth on this cell)" in printed
    assert "estimated ‖ē_T‖" in printed and "no ground truth on this cell)" in printed
    assert not any(line.startswith(("terminal ‖ē_T‖", "IoU")) for line in printed.splitlines())
    assert "not measured    true ‖ē_T‖, IoU" in printed
    assert "estimated ‖ē‖=" in printed  # the progress line labels its numbers too
    assert "CAN link        virtual" in printed


def test_its_recording_holds_the_estimate_and_the_frames_and_no_true_mesh(real_run):
    recorded = RrdFrames(real_run.recording)
    calls = list(recorded.calls())
    assert len(calls) > 0 and recorded.holds_estimates
    assert calls[0].frame.depth.shape == (480, 640)
    assert any(call.run_estimate is not None for call in calls)
    assert recorded.pad_radius_m == pytest.approx(real_run.pad_radius_m)
    columns = recording_columns(real_run.recording)
    assert "/world/true" not in columns and "/plots/error_mm/true" not in columns
    assert "/plots/flatness/true" not in columns
    for entity in ("world/estimate", "plots/error_mm/estimate", "plots/flatness/estimate"):
        assert f"/{entity}:" in columns
    assert "/world/pads:Points3D:positions" in columns


def test_its_recorded_frames_replay_to_the_run_s_estimates(real_run, tmp_path):
    out = tmp_path / "replay"
    argv = ["estimate", "--frames", str(real_run.recording), "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    comparison = summary["comparison_with_run"]
    assert summary["config"]["cell"]["type"] == "can"
    assert comparison["compared_calls"] > 0 and comparison["yield_mismatches"] == 0
    assert comparison["max_difference_m"] == 0.0


@pytest.mark.parametrize("suite", [[], ["--suite", "paper"]])
def test_the_protocol_s_metrics_refuse_a_real_cell_in_one_line(template, tmp_path, capsys, suite):
    with emulated_controller(template) as controller:
        config = write_cell_yaml(tmp_path / "my_cell.yaml", controller)
        argv = ["evaluate", "--config", str(config), "--trials", "1", "--out", str(tmp_path / "ev")]
        assert main([*argv, *suite, "--no-progress"]) == 2
        assert controller.emulator.stats.commands == 0  # refused before the cell was built
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0
    assert error.startswith("rtff: error: cell.type can: metrics on the true mesh")
    assert "need a cell with ground truth" in error and "rtff run reports" in error


def recording_columns(path) -> str:
    import rerun.dataframe

    schema = rerun.dataframe.load_recording(path).schema()
    return "\n".join(str(c).split("\n")[0] for c in schema.component_columns())


def estimated_point(time_s: float, error_m: float | None, flatness: float | None) -> TracePoint:
    return TracePoint(time_s, error_m, flatness, "coarse")


def test_the_progress_line_labels_the_estimate_and_shows_none_before_the_first():
    shown = io.StringIO()
    line = ProgressLine(shown)
    for point in (estimated_point(0.0, None, None), estimated_point(5.0, 0.0123, 0.9)):
        line(EpisodeProgress(point, point.mean_error_m, "RunCoarsePolicy", "", None, "estimate"))
    first, second = shown.getvalue().splitlines()
    assert "estimated ‖ē‖=     - mm  Φ=    -" in first
    assert "estimated ‖ē‖=  12.3 mm  Φ=0.900" in second


def test_an_episode_without_any_estimate_says_so_and_has_no_numbers():
    result = EstimatedEpisodeResult(
        terminal_error_m=None,
        terminal_flatness=None,
        estimate_age_s=None,
        estimates_seen=0,
        converged=False,
        time_s=0.1,
        time_to_converge_s=None,
        phase_time_s={"safety": 0.1},
        phase_switches=0,
        max_force_n=0.0,
        ended_by="safety",
        safety_fault="lost perception: no estimate within 5.0 s",
        stalls=(),
        placements=(),
        initial_error_m=None,
        initial_flatness=None,
        seed=0,
        target=(0.0, 0.0, 0.0),
        trace=(TracePoint(0.05, None, None, "safety"), TracePoint(0.1, None, None, "safety")),
    )
    text = result.format_summary()
    assert (
        "estimated ‖ē_T‖ none: no estimate in this episode (no ground truth on this cell)" in text
    )
    assert "estimated Φ" not in text and "last estimate" not in text
    assert "ended by        safety (lost perception: no estimate within 5.0 s)" in text
    data = result.to_json()
    assert data["measured_on"] == "estimate" and data["terminal_error_m"] is None
    assert data["trace"]["mean_error_m"] == [None, None]
    json.dumps(data, allow_nan=False)  # plain JSON: no NaN stands in for a missing estimate
