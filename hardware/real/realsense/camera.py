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

Reads do not wait for the next frame: a read returns the newest frameset, so a control tick that
reads the camera is never held up by it (a frame's timestamp says how old it is).

Timestamps: the time at which the host received the frameset, on the camera's ``clock``
(``time.monotonic`` unless given), so frames compare with everything else on that clock.

Lost link: when the newest frameset is older than ``read_timeout_s`` (a USB link dropped, the
device reset), the read raises :class:`CameraLinkLostError` and a thread closes the device and
opens it again, waiting ``reconnect_backoff_s`` before the first attempt and twice as long
before each next one, up to ``reconnect_attempts``. Reads meanwhile raise at once (the Safety
branch sees the last frame age); once reopened they go on; after the last attempt they raise
that the link could not be reopened, until :meth:`RealSenseRgbdCamera.connect` is called again.

pyrealsense2 is imported only by :meth:`connect`, so this module imports without it.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hardware.cell import CameraDriverConfig
from hardware.interfaces import CameraIntrinsics, ConnectionContext, RgbdCamera, RgbdFrame
from hardware.real.realsense.errors import CameraLinkLostError, UncalibratedCameraError
from hardware.real.realsense.sdk import DeviceInfo
from hardware.real.realsense.stream import RealSenseStream, StreamSettings, one_line, open_stream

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

    @property
    def stream_settings(self) -> StreamSettings:
        """The keys that say what to open and how to stream it."""
        return StreamSettings(
            self.serial_number_or_name,
            (self.color_width, self.color_height),
            (self.depth_width, self.depth_height),
            self.fps,
            self.warmup_s,
        )

    def build(self, clock: Callable[[], float] = time.monotonic) -> RgbdCamera:
        """The camera (not yet connected; :meth:`RgbdCamera.connect` opens the device)."""
        return RealSenseRgbdCamera(self, clock)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


class RealSenseRgbdCamera(ConnectionContext):
    """An Intel RealSense camera (implements :class:`~hardware.interfaces.RgbdCamera`).

    Reads never wait for the next frame (they run in the control tick): :meth:`read` returns the
    newest frameset, the same one again until a newer arrives. A link lost is reopened on a
    thread of its own, so a read meanwhile raises at once (see the module's doc).

    Args:
        config: the device, streams, depth range, warm-up, reconnect policy and pose.
        clock: the clock frame timestamps are on, s (a cell passes its own).
    """

    def __init__(
        self, config: RealSenseCameraConfig, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config
        self._clock = clock
        self._lock = threading.Lock()
        self._stream: RealSenseStream | None = None
        self._last: RealSenseStream | None = None
        self._lost = ""  # why there is no stream while the link is lost, "" otherwise
        self._reopener: threading.Thread | None = None
        self._stop_reopening = threading.Event()

    @property
    def device(self) -> DeviceInfo | None:
        """The device this camera opened last (None before the first connect)."""
        return None if self._last is None else self._last.device

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The colour stream's pinhole intrinsics, as the device reports them.

        Raises:
            RuntimeError: the camera has not been connected yet.
        """
        if self._last is None:
            raise RuntimeError("RealSense camera: connect() first, the intrinsics come from it")
        return self._last.intrinsics

    def connect(self) -> None:
        """Open the device and stream until warmed up; idempotent (also while reopening).

        Raises:
            RealSenseUnavailableError: pyrealsense2 is missing, or no such device is connected.
            ConnectionError: the device does not stream the configured modes.
        """
        with self._lock:
            if self._stream is not None or self._reopener is not None:
                return
        stream = open_stream(self.config.stream_settings)
        with self._lock:
            self._stream = self._last = stream
            self._lost = ""

    def is_connected(self) -> bool:
        """Whether frames are streaming (False while a lost link is being reopened)."""
        return self._stream is not None

    def disconnect(self) -> None:
        """Stop reopening, stop the streams and close the device; idempotent."""
        self._stop_reopening.set()
        with self._lock:
            reopener = self._reopener
        if reopener is not None:
            reopener.join()
        with self._lock:
            stream, self._stream = self._stream, None
            self._reopener, self._lost = None, ""
            self._stop_reopening.clear()
        if stream is not None:
            stream.close()

    def read(self) -> RgbdFrame:
        """The newest frame, in Σw by the calibrated pose.

        Raises:
            UncalibratedCameraError: ``pose`` is not set (run ``rtff calibrate-camera``).
            CameraLinkLostError: no frame within ``read_timeout_s``: the link is being reopened,
                or could not be.
        """
        if self.config.pose is None:
            raise UncalibratedCameraError(
                "camera.pose is not set: the RealSense camera is not calibrated; run "
                "`rtff calibrate-camera`, which writes its pose into the cell's config"
            )
        return self._frame(self.config.pose.camera_to_world, fresh=False)

    def read_uncalibrated(self) -> RgbdFrame:
        """The next frame not read before, in the camera's optical frame (identity pose).

        For the calibration, which measures the pose and wants distinct frames (it waits up to
        ``read_timeout_s`` for one); perception reads through :meth:`read`.

        Raises:
            CameraLinkLostError: as :meth:`read`.
        """
        return self._frame(np.eye(4), fresh=True)

    def _frame(self, camera_to_world: np.ndarray, fresh: bool) -> RgbdFrame:
        with self._lock:
            stream, lost = self._stream, self._lost
        if stream is None:
            if lost:
                raise CameraLinkLostError(lost)
            raise RuntimeError("RealSense camera: connect() before reading frames")
        try:
            color, units, arrived = stream.camera.latest_frameset(self.config.read_timeout_s, fresh)
        except (TimeoutError, RuntimeError) as error:
            raise CameraLinkLostError(self._lose(stream, error)) from None
        age_s = max(0.0, time.perf_counter() - arrived)
        depth = units.astype(np.float32) * np.float32(stream.depth_scale_m)
        depth[(depth < self.config.depth_min_m) | (depth > self.config.depth_max_m)] = 0.0
        return RgbdFrame(
            np.array(color, dtype=np.uint8),
            depth,
            stream.intrinsics,
            np.array(camera_to_world, dtype=float),
            float(self._clock() - age_s),
        )

    def _lose(self, stream: RealSenseStream, cause: Exception) -> str:
        """Drop a stream whose link is lost and start reopening it; what a read says meanwhile."""
        attempts = self.config.reconnect_attempts
        with self._lock:
            if self._stream is stream:
                self._stream = None
                self._lost = (
                    f"RealSense camera {stream.device}: link lost ({one_line(cause)}); reopening "
                    f"it (up to {attempts} attempts)"
                    if attempts
                    else self._not_reopened(stream, cause)
                )
                self._reopener = threading.Thread(
                    target=self._reopen, args=(stream, cause), name="rtff-realsense-reopen"
                )
                self._reopener.daemon = True
                self._reopener.start()
            return self._lost

    def _reopen(self, lost: RealSenseStream, cause: Exception) -> None:
        """Close the lost stream, then open the device again with doubling waits between tries."""
        with contextlib.suppress(Exception):  # a device that is gone may not stop cleanly
            lost.close()
        wait_s = self.config.reconnect_backoff_s
        for _ in range(self.config.reconnect_attempts):
            if self._stop_reopening.wait(wait_s):
                return
            wait_s *= 2.0
            try:
                stream = open_stream(self.config.stream_settings)
            except Exception as error:  # the SDK raises its own errors while a device re-enumerates
                cause = error
                continue
            with self._lock:
                if not self._stop_reopening.is_set():
                    self._stream = self._last = stream
                    self._lost, self._reopener = "", None
                    return
            stream.close()  # disconnected meanwhile
            return
        with self._lock:
            self._reopener, self._lost = None, self._not_reopened(lost, cause)

    def _not_reopened(self, lost: RealSenseStream, cause: Exception) -> str:
        return (
            f"RealSense camera {lost.device}: link lost and not reopened after "
            f"{self.config.reconnect_attempts} attempts (last: {one_line(cause)}); check its "
            "USB 3 cable and run `rs-enumerate-devices`"
        )
