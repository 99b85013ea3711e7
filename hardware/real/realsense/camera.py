"""The RealSense RGB-D camera (``cell.camera.type: realsense``) behind :class:`RgbdCamera`.

Built on LeRobot's ``RealSenseCamera`` (:mod:`hardware.real.realsense.aligned_camera`): colour
and depth stream at the configured resolutions and rate, depth is aligned onto the colour grid,
converted to metres with the device's own depth scale and clipped to the configured range, and
the intrinsics are the colour stream's as the device reports them.

Frames and the pose: a frame for perception needs the camera's pose in Σw, which
``rtff calibrate-camera`` measures and writes into ``cell.camera.pose``. :meth:`read` refuses
while there is none (:class:`UncalibratedCameraError`); :meth:`read_uncalibrated` is what the
calibration reads: the same frame in the camera's own optical frame (identity
``camera_to_world``).

Timestamps: the time at which the host received the frameset, on the camera's ``clock``
(``time.monotonic`` unless given), so frames compare with everything else on that clock.

Lost link: a read that gets no new frame within ``read_timeout_s`` (a USB link dropped, the
device reset) closes the device and reopens it, waiting ``reconnect_backoff_s`` before the first
attempt and twice as long before each next one, up to ``reconnect_attempts``; then it raises
:class:`CameraLinkLostError` and the camera stays disconnected.

pyrealsense2 is imported only by :meth:`connect`, so this module imports without it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hardware.cell import CameraDriverConfig
from hardware.interfaces import CameraIntrinsics, ConnectionContext, RgbdCamera, RgbdFrame
from hardware.real.realsense.errors import CameraLinkLostError, UncalibratedCameraError
from hardware.real.realsense.sdk import DeviceInfo, find_device, import_pyrealsense2, list_devices

RATES_HZ = (6, 15, 30, 60, 90)
"""Frame rates RealSense devices stream at; a device offers a subset for each resolution."""


@CameraDriverConfig.register_subclass("realsense")
@dataclass(frozen=True)
class RealSenseCameraConfig(CameraDriverConfig):
    """An Intel RealSense RGB-D camera (L515, D4xx) through LeRobot's ``RealSenseCamera``.

    The defaults are modes that both the L515 and the D435 stream: colour 1280x720 and depth
    640x480 at 30 Hz (the L515 also streams depth at 1024x768, the D435 at 848x480, its best
    depth resolution). Depth is aligned to the colour stream, so frames have the colour
    resolution.

    Attributes:
        serial_number_or_name: the device's serial number (``rs-enumerate-devices`` lists it) or
            its name (``Intel RealSense L515``; must be unique); None takes the first device.
        color_width: colour stream width, pixels.
        color_height: colour stream height, pixels.
        depth_width: depth stream width, pixels (before alignment to colour).
        depth_height: depth stream height, pixels.
        fps: frame rate of both streams, Hz (one rate, so that each depth frame pairs with a
            colour frame).
        depth_min_m: depth nearer than this is treated as no return (0), m.
        depth_max_m: depth farther than this is treated as no return (0), m.
        warmup_s: how long :meth:`connect` streams before it returns, s (LeRobot's camera warms
            up for at least 1 s).
        read_timeout_s: how long a read waits for a new frame before it counts the link as lost.
        reconnect_attempts: how many times a lost link is reopened before a read gives up (0: a
            lost link fails the read at once).
        reconnect_backoff_s: wait before the first reopening, s; it doubles with each attempt.
        pose: the camera's pose in Σw (``rtff calibrate-camera`` writes it); None: uncalibrated.
    """

    serial_number_or_name: str | None = None
    color_width: int = 1280
    color_height: int = 720
    depth_width: int = 640
    depth_height: int = 480
    fps: int = 30
    depth_min_m: float = 0.1
    depth_max_m: float = 2.0
    warmup_s: float = 1.0
    read_timeout_s: float = 1.0
    reconnect_attempts: int = 3
    reconnect_backoff_s: float = 0.5

    def __post_init__(self) -> None:
        if self.serial_number_or_name is not None and not str(self.serial_number_or_name).strip():
            raise ValueError(
                "serial_number_or_name must name a device (serial or name) or be null for the "
                "first device, got an empty string"
            )
        for name in ("color_width", "color_height", "depth_width", "depth_height"):
            if not _is_int(getattr(self, name)) or getattr(self, name) <= 0:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        if not _is_int(self.fps) or self.fps not in RATES_HZ:
            raise ValueError(f"fps must be one of {RATES_HZ} Hz, got {self.fps!r}")
        if not (math.isfinite(self.depth_min_m) and self.depth_min_m >= 0.0):
            raise ValueError(f"depth_min_m must be finite and >= 0, got {self.depth_min_m}")
        if not (math.isfinite(self.depth_max_m) and self.depth_max_m > self.depth_min_m):
            raise ValueError(
                f"depth_max_m must be finite and > depth_min_m ({self.depth_min_m}), "
                f"got {self.depth_max_m}"
            )
        if not (math.isfinite(self.warmup_s) and self.warmup_s >= 1.0):
            raise ValueError(
                f"warmup_s must be >= 1 s (LeRobot's RealSense camera warms up at least 1 s), "
                f"got {self.warmup_s}"
            )
        if not (math.isfinite(self.read_timeout_s) and self.read_timeout_s > 0.0):
            raise ValueError(f"read_timeout_s must be finite and > 0, got {self.read_timeout_s}")
        if not _is_int(self.reconnect_attempts) or self.reconnect_attempts < 0:
            raise ValueError(
                f"reconnect_attempts must be an integer >= 0, got {self.reconnect_attempts!r}"
            )
        if not (math.isfinite(self.reconnect_backoff_s) and self.reconnect_backoff_s >= 0.0):
            raise ValueError(
                f"reconnect_backoff_s must be finite and >= 0, got {self.reconnect_backoff_s}"
            )

    def build(self) -> RgbdCamera:
        """The camera (not yet connected; :meth:`RgbdCamera.connect` opens the device)."""
        return RealSenseRgbdCamera(self)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


class RealSenseRgbdCamera(ConnectionContext):
    """An Intel RealSense camera (implements :class:`~hardware.interfaces.RgbdCamera`).

    Args:
        config: the device, streams, depth range, warm-up, reconnect policy and pose.
        clock: the clock frame timestamps are on, s (a cell passes its own).
    """

    def __init__(
        self, config: RealSenseCameraConfig, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config
        self._clock = clock
        self._device: Any = None
        self._info: DeviceInfo | None = None
        self._intrinsics: CameraIntrinsics | None = None
        self._depth_scale_m = 0.0

    @property
    def device(self) -> DeviceInfo | None:
        """The device this camera opened last (None before the first connect)."""
        return self._info

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The colour stream's pinhole intrinsics, as the device reports them.

        Raises:
            RuntimeError: the camera has not been connected yet.
        """
        if self._intrinsics is None:
            raise RuntimeError("RealSense camera: connect() first, the intrinsics come from it")
        return self._intrinsics

    def connect(self) -> None:
        """Open the device and stream until warmed up; idempotent.

        Raises:
            RealSenseUnavailableError: pyrealsense2 is missing, or no such device is connected.
            ConnectionError: the device does not stream the configured modes.
        """
        if self._device is None:
            self._device = self._open()

    def is_connected(self) -> bool:  # noqa: D102
        return self._device is not None

    def disconnect(self) -> None:
        """Stop the streams and close the device; idempotent."""
        device, self._device = self._device, None
        if device is not None:
            _close(device)

    def read(self) -> RgbdFrame:
        """The next frame, in Σw by the calibrated pose.

        Raises:
            UncalibratedCameraError: ``pose`` is not set (run ``rtff calibrate-camera``).
            CameraLinkLostError: the link was lost and could not be reopened.
        """
        if self.config.pose is None:
            raise UncalibratedCameraError(
                "camera.pose is not set: the RealSense camera is not calibrated; run "
                "`rtff calibrate-camera`, which writes its pose into the cell's config"
            )
        return self._frame(self.config.pose.camera_to_world)

    def read_uncalibrated(self) -> RgbdFrame:
        """The next frame in the camera's optical frame (``camera_to_world`` the identity).

        For the calibration, which measures the pose; perception reads through :meth:`read`.

        Raises:
            CameraLinkLostError: the link was lost and could not be reopened.
        """
        return self._frame(np.eye(4))

    def _frame(self, camera_to_world: np.ndarray) -> RgbdFrame:
        if self._device is None:
            raise RuntimeError("RealSense camera: connect() before reading frames")
        color, depth_units, arrived = self._read_frameset()
        age_s = max(0.0, time.perf_counter() - arrived)
        depth = depth_units.astype(np.float32) * np.float32(self._depth_scale_m)
        depth[(depth < self.config.depth_min_m) | (depth > self.config.depth_max_m)] = 0.0
        return RgbdFrame(
            np.ascontiguousarray(color, dtype=np.uint8).copy(),
            depth,
            self.intrinsics,
            np.array(camera_to_world, dtype=float),
            float(self._clock() - age_s),
        )

    def _read_frameset(self) -> tuple[np.ndarray, np.ndarray, float]:
        """A frameset, reopening the device while the link is lost (see the module's doc)."""
        timeout_s = self.config.read_timeout_s
        try:
            return self._device.read_frameset(timeout_s)
        except (TimeoutError, RuntimeError) as error:
            cause: Exception = error
        backoff_s = self.config.reconnect_backoff_s
        for _ in range(self.config.reconnect_attempts):
            self.disconnect()
            time.sleep(backoff_s)
            backoff_s *= 2.0
            try:
                self._device = self._open()
                return self._device.read_frameset(timeout_s)
            except (ConnectionError, TimeoutError, RuntimeError) as error:
                cause = error
        self.disconnect()
        raise CameraLinkLostError(
            f"RealSense camera {self._info}: link lost and not reopened after "
            f"{self.config.reconnect_attempts} attempts (last: {_one_line(cause)}); check its "
            "USB 3 cable and run `rs-enumerate-devices`"
        )

    def _open(self) -> Any:
        """A started :class:`AlignedRealSenseCamera` of the configured device."""
        rs = import_pyrealsense2()
        from hardware.real.realsense.aligned_camera import AlignedRealSenseCamera

        info = find_device(list_devices(rs), self.config.serial_number_or_name)
        self._info = info
        config = self.config
        device = AlignedRealSenseCamera(
            info.serial_number,
            rs,
            (config.color_width, config.color_height),
            (config.depth_width, config.depth_height),
            config.fps,
            config.warmup_s,
        )
        try:
            device.connect()
            intrinsics = device.color_intrinsics()
            self._depth_scale_m = device.depth_scale_m()
        except Exception as error:
            _close(device)
            raise ConnectionError(
                f"RealSense camera {info}: did not stream colour {config.color_width}x"
                f"{config.color_height} and depth {config.depth_width}x{config.depth_height} "
                f"at {config.fps} Hz ({_one_line(error)}); `rs-enumerate-devices` lists the "
                "modes it supports"
            ) from None
        self._intrinsics = CameraIntrinsics(
            int(intrinsics.width),
            int(intrinsics.height),
            float(intrinsics.fx),
            float(intrinsics.fy),
            float(intrinsics.ppx),
            float(intrinsics.ppy),
        )
        return device


def _close(device: Any) -> None:
    """Stop a LeRobot camera whatever state its connect left it in."""
    if device.is_connected or device.thread is not None:
        device.disconnect()


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__
