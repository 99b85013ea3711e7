"""The RealSense camera on LeRobot's ``RealSenseCamera``, against a fake ``pyrealsense2``.

The fake stands in for the vendor SDK only: LeRobot's camera (its pipeline, read thread and
warm-up) and rtff's driver run as they do on a device. It streams a colour image and a depth
image at their own resolutions, and aligns depth onto the colour grid only when asked through
``rs.align``. A test at the end runs on a real device and skips without one.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from lerobot.cameras.realsense import camera_realsense

from app.config_files import dump, load_config
from hardware.cell import CameraDriverConfig, CameraPose
from hardware.interfaces import RgbdCamera
from hardware.real.can.cell import CanCellConfig
from hardware.real.realsense.camera import RealSenseCameraConfig, RealSenseRgbdCamera
from hardware.real.realsense.errors import (
    CameraLinkLostError,
    RealSenseUnavailableError,
    UncalibratedCameraError,
)

L515_DEPTH_SCALE_M = 0.00025  # metres per unit: an L515's default (a D4xx reports 0.001)
TABLE_M = 0.9
FAR_M = 3.0  # beyond the config's default depth_max_m


class FakeDevice:
    """One RealSense device: what it is, what it streams, and a USB link that can drop."""

    def __init__(self, name: str = "Intel RealSense L515", serial: str = "f0220485") -> None:
        self.name = name
        self.serial = serial
        self.depth_scale = L515_DEPTH_SCALE_M
        self.color_modes = {(1280, 720, 30), (640, 480, 30)}
        self.depth_modes = {(640, 480, 30), (1024, 768, 30)}
        self.intrinsics = {"fx": 905.5, "fy": 904.75, "ppx": 641.25, "ppy": 362.5}
        self.link = 0  # bumped by drop_link: pipelines started before stop streaming
        self.absent_for: float = 0  # enumerations the device stays invisible for
        self.frames = 0
        self.drop_seen = threading.Event()

    def drop_link(self, absent_for: float) -> None:
        """Unplug: streaming stops; the device is gone for ``absent_for`` enumerations.

        Returns once a stream has waited in vain, so no frameset is still on its way to the
        reader (the one that arrived last may not have been read yet).
        """
        self.drop_seen.clear()
        self.link += 1
        self.absent_for = absent_for
        self.drop_seen.wait(timeout=5.0)

    def depth_units(self, width: int, height: int) -> np.ndarray:
        """The table at TABLE_M, a block with no return and a block beyond the range."""
        depth_m = np.full((height, width), TABLE_M)
        depth_m[: height // 4, : width // 4] = 0.0
        depth_m[-height // 4 :, -width // 4 :] = FAR_M
        return np.round(depth_m / self.depth_scale).astype(np.uint16)

    def color(self, width: int, height: int) -> np.ndarray:
        self.frames += 1
        image = np.zeros((height, width, 3), dtype=np.uint8)
        image[..., 0] = self.frames % 256
        image[..., 1] = 100 + self.link  # which connection streamed it
        return image


class FakePyRealSense2:
    """The calls of ``pyrealsense2`` that LeRobot's camera and rtff's driver make."""

    camera_info = SimpleNamespace(name="name", serial_number="serial_number")
    stream = SimpleNamespace(color="color", depth="depth")
    format = SimpleNamespace(rgb8="rgb8", z16="z16")

    def __init__(self, *devices: FakeDevice) -> None:
        self.devices = list(devices)
        self.enumerations = 0
        self.started: list[_Pipeline] = []

    def visible(self) -> list[FakeDevice]:
        return [d for d in self.devices if d.absent_for <= 0]

    def context(self) -> _Context:
        return _Context(self)

    def pipeline(self) -> _Pipeline:
        return _Pipeline(self)

    class config:  # noqa: N801 (the SDK's name)
        def __init__(self) -> None:
            self.serial = None
            self.streams: dict[str, tuple] = {}

        def enable_device(self, serial: str) -> None:
            self.serial = serial

        def enable_stream(self, stream, width, height, fmt, fps) -> None:
            self.streams[stream] = (width, height, fmt, fps)

    class align:  # noqa: N801
        def __init__(self, to: str) -> None:
            assert to == "color"

        def process(self, frames: _Frameset) -> _Frameset:
            height, width = frames.color.shape[:2]
            rows = np.arange(height) * frames.depth.shape[0] // height
            cols = np.arange(width) * frames.depth.shape[1] // width
            return _Frameset(frames.color, frames.depth[np.ix_(rows, cols)])


class _Context:
    def __init__(self, rs: FakePyRealSense2) -> None:
        self.rs = rs

    def query_devices(self) -> list[_DeviceHandle]:
        self.rs.enumerations += 1
        handles = [_DeviceHandle(d) for d in self.rs.visible()]
        for device in self.rs.devices:
            device.absent_for -= 1
        return handles


class _DeviceHandle:
    def __init__(self, device: FakeDevice) -> None:
        self.device = device

    def get_info(self, key: str) -> str:
        return {"name": self.device.name, "serial_number": self.device.serial}[key]

    def first_depth_sensor(self) -> SimpleNamespace:
        return SimpleNamespace(get_depth_scale=lambda: self.device.depth_scale)


class _Pipeline:
    def __init__(self, rs: FakePyRealSense2) -> None:
        self.rs = rs
        self.stopped = threading.Event()
        self.device: FakeDevice | None = None

    def start(self, config: FakePyRealSense2.config) -> _Profile:
        found = [d for d in self.rs.visible() if d.serial == config.serial]
        if not found:
            raise RuntimeError("No device connected")
        device = found[0]
        (cw, ch, cf, cfps), (dw, dh, df, dfps) = config.streams["color"], config.streams["depth"]
        if (cw, ch, cfps) not in device.color_modes or (dw, dh, dfps) not in device.depth_modes:
            raise RuntimeError("Couldn't resolve requests")
        assert (cf, df) == ("rgb8", "z16")
        self.device, self.link, self.config = device, device.link, config
        self.rs.started.append(self)
        return _Profile(self)

    def try_wait_for_frames(self, timeout_ms: int) -> tuple[bool, _Frameset | None]:
        device = self.device
        if device.link != self.link:
            device.drop_seen.set()
            self.stopped.wait(timeout_ms / 1000.0)  # a dead link: nothing arrives
            return False, None
        if self.stopped.wait(1.0 / 30.0):
            return False, None
        if device.link != self.link:
            device.drop_seen.set()
            return False, None
        cw, ch = self.config.streams["color"][:2]
        dw, dh = self.config.streams["depth"][:2]
        return True, _Frameset(device.color(cw, ch), device.depth_units(dw, dh))

    def stop(self) -> None:
        self.stopped.set()


class _Profile:
    def __init__(self, pipeline: _Pipeline) -> None:
        self.pipeline = pipeline

    def get_stream(self, stream: str) -> SimpleNamespace:
        width, height, _, fps = self.pipeline.config.streams[stream]
        intrinsics = SimpleNamespace(width=width, height=height, **self.pipeline.device.intrinsics)
        profile = SimpleNamespace(
            fps=lambda: fps,
            width=lambda: width,
            height=lambda: height,
            get_intrinsics=lambda: intrinsics,
        )
        profile.as_video_stream_profile = lambda: profile
        return profile

    def get_device(self) -> _DeviceHandle:
        return _DeviceHandle(self.pipeline.device)


class _Frameset:
    def __init__(self, color: np.ndarray, depth: np.ndarray) -> None:
        self.color, self.depth = color, depth

    def get_color_frame(self) -> SimpleNamespace:
        return SimpleNamespace(get_data=lambda: self.color)

    def get_depth_frame(self) -> SimpleNamespace:
        return SimpleNamespace(get_data=lambda: self.depth)


@pytest.fixture
def fake_sdk(monkeypatch):
    """Installs a fake ``pyrealsense2`` (for rtff and for LeRobot's camera module); returns it."""

    def install(*devices: FakeDevice) -> FakePyRealSense2:
        rs = FakePyRealSense2(*devices)
        monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
        monkeypatch.setattr(camera_realsense, "rs", rs, raising=False)
        return rs

    return install


POSE = CameraPose(position_m=(0.05, -0.02, 1.1), rotation_vector_rad=(3.1, 0.05, -0.02))
QUICK = RealSenseCameraConfig(
    pose=POSE, read_timeout_s=0.3, reconnect_attempts=2, reconnect_backoff_s=0.01
)


def test_frames_are_aligned_on_the_colour_grid_in_metres_with_the_device_intrinsics(fake_sdk):
    rs = fake_sdk(FakeDevice())
    offset = 500.0
    camera = RealSenseRgbdCamera(QUICK, clock=lambda: time.monotonic() + offset)
    before = time.monotonic() + offset
    with camera:
        first = camera.read()
        second = camera.read_uncalibrated()  # waits for a frameset not read before
        after = time.monotonic() + offset
    assert isinstance(camera, RgbdCamera)
    assert first.rgb.shape == (720, 1280, 3) and first.rgb.dtype == np.uint8
    assert first.depth.shape == (720, 1280) and first.depth.dtype == np.float32
    assert rs.started[0].config.streams["depth"] == (640, 480, "z16", 30)
    np.testing.assert_allclose(first.depth[360, 640], TABLE_M, atol=1e-6)  # 3600 units of 0.25 mm
    assert first.depth[0, 0] == 0.0  # no return
    assert first.depth[-1, -1] == 0.0  # beyond depth_max_m
    intrinsics = first.intrinsics
    assert (intrinsics.width, intrinsics.height) == (1280, 720)
    assert (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy) == (
        905.5,
        904.75,
        641.25,
        362.5,
    )
    np.testing.assert_allclose(first.camera_to_world, POSE.camera_to_world)
    assert before <= first.timestamp < second.timestamp <= after
    assert first.rgb[0, 0, 0] != second.rgb[0, 0, 0]


def test_depth_follows_the_device_depth_scale_and_the_configured_range(fake_sdk):
    device = FakeDevice("Intel RealSense D435", "123456789012")
    device.depth_scale = 0.001
    device.depth_modes.add((848, 480, 30))
    fake_sdk(device)
    config = replace(QUICK, depth_width=848, depth_height=480, depth_max_m=0.8)
    with RealSenseRgbdCamera(config) as camera:
        frame = camera.read()
    assert camera.device.serial_number == "123456789012"
    assert not np.any(frame.depth)  # the table at 0.9 m now lies beyond depth_max_m = 0.8 m
    with RealSenseRgbdCamera(replace(config, depth_max_m=2.0)) as camera:
        np.testing.assert_allclose(camera.read().depth[360, 640], TABLE_M, atol=1e-6)


def test_an_uncalibrated_camera_refuses_frames_for_perception_but_gives_them_to_calibration(
    fake_sdk,
):
    fake_sdk(FakeDevice())
    with RealSenseRgbdCamera(replace(QUICK, pose=None)) as camera:
        with pytest.raises(UncalibratedCameraError, match="rtff calibrate-camera"):
            camera.read()
        frame = camera.read_uncalibrated()
    np.testing.assert_array_equal(frame.camera_to_world, np.eye(4))
    assert frame.depth.shape == (720, 1280)


def test_a_missing_sdk_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # import fails as if not installed
    camera = RealSenseRgbdCamera(QUICK)
    with pytest.raises(RealSenseUnavailableError) as error:
        camera.connect()
    assert "pip install 'rtff[realsense]'" in str(error.value)
    assert "\n" not in str(error.value)
    assert not camera.is_connected()


def test_the_module_imports_without_the_sdk_or_lerobot_camera():
    code = textwrap.dedent(
        """
        import sys
        import hardware.real.realsense.camera
        from hardware.cell import CameraDriverConfig
        assert "realsense" in CameraDriverConfig.get_known_choices()
        assert "pyrealsense2" not in sys.modules and "lerobot" not in sys.modules
        """
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_no_device_and_an_unknown_device_say_what_was_found(fake_sdk):
    fake_sdk()
    with pytest.raises(RealSenseUnavailableError, match="no RealSense device is connected"):
        RealSenseRgbdCamera(QUICK).connect()
    fake_sdk(FakeDevice(), FakeDevice("Intel RealSense D435", "123456789012"))
    with pytest.raises(RealSenseUnavailableError) as error:
        RealSenseRgbdCamera(replace(QUICK, serial_number_or_name="999")).connect()
    assert str(error.value) == (
        "camera.serial_number_or_name: no RealSense device '999' is connected; found: "
        "Intel RealSense L515 (serial f0220485), Intel RealSense D435 (serial 123456789012)"
    )


def test_a_device_is_found_by_serial_or_unique_name(fake_sdk):
    fake_sdk(FakeDevice(), FakeDevice("Intel RealSense D435", "123456789012"))
    for wanted, serial in (("f0220485", "f0220485"), ("Intel RealSense D435", "123456789012")):
        with RealSenseRgbdCamera(replace(QUICK, serial_number_or_name=wanted)) as camera:
            assert camera.device.serial_number == serial
    fake_sdk(FakeDevice("Intel RealSense D435", "1"), FakeDevice("Intel RealSense D435", "2"))
    with pytest.raises(RealSenseUnavailableError, match="several devices are named"):
        RealSenseRgbdCamera(replace(QUICK, serial_number_or_name="Intel RealSense D435")).connect()


def test_a_mode_the_device_does_not_stream_is_refused_in_one_line(fake_sdk):
    fake_sdk(FakeDevice())
    camera = RealSenseRgbdCamera(replace(QUICK, depth_width=848))
    with pytest.raises(ConnectionError) as error:
        camera.connect()
    message = str(error.value)
    assert "did not stream colour 1280x720 and depth 848x480 at 30 Hz" in message
    assert "rs-enumerate-devices" in message and "\n" not in message
    assert not camera.is_connected()


def wait_for(condition, what: str) -> None:
    """Poll ``condition`` until it holds; fail if it has not after 20 s (a hang, not a speed)."""
    deadline = time.monotonic() + 20.0
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"{what} did not happen")
        time.sleep(0.05)


def drop_and_let_the_last_frame_age(device: FakeDevice, absent_for: float) -> None:
    device.drop_link(absent_for)
    time.sleep(QUICK.read_timeout_s + 0.05)


def read_error(camera: RealSenseRgbdCamera) -> str:
    with pytest.raises(CameraLinkLostError) as error:
        camera.read()
    assert "\n" not in str(error.value)
    return str(error.value)


def test_a_dropped_link_is_reopened_on_its_own_thread_and_reading_goes_on(fake_sdk):
    device = FakeDevice()
    rs = fake_sdk(device)
    with RealSenseRgbdCamera(QUICK) as camera:
        assert camera.read().rgb[0, 0, 1] == 100
        drop_and_let_the_last_frame_age(device, absent_for=1)  # reopened at the second attempt
        message = read_error(camera)
        assert "link lost" in message and "reopening it (up to 2 attempts)" in message
        wait_for(camera.is_connected, "reopening")
        frame = camera.read()
        assert frame.rgb[0, 0, 1] == 101  # from the reopened link
        assert len(rs.started) == 2 and rs.started[0].stopped.is_set()
        assert rs.enumerations == 3
    np.testing.assert_allclose(frame.depth[360, 640], TABLE_M, atol=1e-6)


def test_a_link_that_stays_down_gives_up_after_the_configured_attempts(fake_sdk):
    device = FakeDevice()
    rs = fake_sdk(device)
    camera = RealSenseRgbdCamera(QUICK)
    camera.connect()
    drop_and_let_the_last_frame_age(device, absent_for=float("inf"))
    assert "reopening it (up to 2 attempts)" in read_error(camera)
    wait_for(lambda: "not reopened" in read_error(camera), "giving up")
    message = read_error(camera)
    assert "link lost and not reopened after 2 attempts" in message
    assert "no RealSense device is connected" in message  # the last attempt's cause
    assert not camera.is_connected()
    assert rs.enumerations == 1 + QUICK.reconnect_attempts
    assert all(pipeline.stopped.is_set() for pipeline in rs.started)
    device.absent_for = 0  # plugged in again: connect() opens it anew
    camera.connect()
    assert camera.read().rgb[0, 0, 1] == 101
    camera.disconnect()


def test_no_reconnect_attempts_fail_a_lost_link_at_once(fake_sdk):
    device = FakeDevice()
    rs = fake_sdk(device)
    with RealSenseRgbdCamera(replace(QUICK, reconnect_attempts=0)) as camera:
        drop_and_let_the_last_frame_age(device, absent_for=0)
        assert "not reopened after 0 attempts" in read_error(camera)
        assert "not reopened after 0 attempts" in read_error(camera)
    assert len(rs.started) == 1


def test_disconnect_stops_reopening(fake_sdk):
    device = FakeDevice()
    rs = fake_sdk(device)
    camera = RealSenseRgbdCamera(replace(QUICK, reconnect_backoff_s=60.0))
    camera.connect()
    drop_and_let_the_last_frame_age(device, absent_for=0)
    assert "reopening" in read_error(camera)
    camera.connect()  # already reopening: nothing new
    camera.disconnect()
    assert not camera.is_connected() and len(rs.started) == 1
    with pytest.raises(RuntimeError, match="connect"):
        camera.read()


def test_disconnect_is_idempotent_and_connect_reopens(fake_sdk):
    rs = fake_sdk(FakeDevice())
    camera = RealSenseRgbdCamera(QUICK)
    camera.disconnect()
    camera.connect()
    camera.connect()  # already open: nothing new
    assert len(rs.started) == 1
    camera.disconnect()
    camera.disconnect()
    assert not camera.is_connected() and rs.started[0].stopped.is_set()
    with pytest.raises(RuntimeError, match="connect"):
        camera.read()
    camera.connect()
    assert camera.read().depth.shape == (720, 1280)
    camera.disconnect()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"serial_number_or_name": " "}, "serial_number_or_name must name a device"),
        ({"color_width": 0}, "color_width must be a positive integer"),
        ({"depth_height": 480.5}, "depth_height must be a positive integer"),
        ({"fps": 25}, "fps must be one of (6, 15, 30, 60, 90) Hz"),
        ({"depth_min_m": -0.1}, "depth_min_m must be finite and >= 0"),
        ({"depth_max_m": 0.1}, "depth_max_m must be finite and > depth_min_m"),
        ({"warmup_s": 0.5}, "warmup_s must be >= 1 s"),
        ({"read_timeout_s": 0.0}, "read_timeout_s must be finite and > 0"),
        ({"reconnect_attempts": -1}, "reconnect_attempts must be an integer >= 0"),
        ({"reconnect_backoff_s": float("nan")}, "reconnect_backoff_s must be finite and >= 0"),
    ],
)
def test_a_bad_config_names_the_key(change, message):
    with pytest.raises(ValueError) as error:
        replace(RealSenseCameraConfig(), **change)
    assert message in str(error.value)


def test_a_can_cell_with_a_realsense_camera_round_trips_through_its_yaml_file(tmp_path):
    path = tmp_path / "cell.yaml"
    path.write_text(
        textwrap.dedent(
            """
            cell:
              type: can
              can: {interface: socketcan, channel: can0}
              camera:
                type: realsense
                serial_number_or_name: "f0220485"
                depth_width: 1024
                depth_height: 768
                reconnect_attempts: 5
                pose: {position_m: [0.05, -0.02, 1.1], rotation_vector_rad: [3.1, 0.05, -0.02]}
            """
        )
    )
    config = load_config(path)
    camera = config.cell.camera
    assert isinstance(config.cell, CanCellConfig)
    assert camera == RealSenseCameraConfig(
        serial_number_or_name="f0220485",
        depth_width=1024,
        depth_height=768,
        reconnect_attempts=5,
        pose=POSE,
    )
    assert isinstance(camera.build(), RealSenseRgbdCamera)
    again = tmp_path / "again.yaml"
    again.write_text(dump(config))
    assert load_config(again) == config
    assert "realsense" in CameraDriverConfig.get_known_choices()


def test_a_can_cell_stamps_its_camera_frames_on_its_own_clock(fake_sdk, template):
    from control.impedance import ImpedanceConfig, ImpedanceController

    fake_sdk(FakeDevice())
    laws = (ImpedanceController(ImpedanceConfig()), ImpedanceController(ImpedanceConfig()))
    cell = CanCellConfig(camera=QUICK).build(template, laws, 20.0, seed=0)
    with cell.camera as camera:
        frame = camera.read()
    assert 0.0 <= frame.timestamp <= cell.now()


def test_a_bad_camera_key_in_a_cell_file_is_one_line_naming_it(tmp_path):
    path = tmp_path / "cell.yaml"
    path.write_text("cell: {type: can, camera: {type: realsense, fps: 25}}\n")
    with pytest.raises(ValueError) as error:
        load_config(path)
    assert "cell.camera" in str(error.value) and "fps must be one of" in str(error.value)


def test_a_real_device_streams_aligned_metric_frames():
    rs = pytest.importorskip("pyrealsense2", reason="pyrealsense2 is not installed")
    if len(rs.context().query_devices()) == 0:
        pytest.skip("no RealSense device is connected")
    with RealSenseRgbdCamera(RealSenseCameraConfig()) as camera:
        frame = camera.read_uncalibrated()
    assert frame.rgb.shape == (720, 1280, 3) and frame.depth.shape == (720, 1280)
    seen = frame.depth[frame.depth > 0]
    assert seen.size > 0 and np.all((seen >= 0.1) & (seen <= 2.0))
    assert frame.intrinsics.width == 1280 and frame.intrinsics.fx > 0
