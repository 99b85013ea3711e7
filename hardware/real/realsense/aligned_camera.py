"""LeRobot's ``RealSenseCamera`` with depth aligned to colour, each at its own resolution.

LeRobot 0.4.4's camera streams depth at the colour resolution and hands out the colour and the
depth of its latest frameset through two separate calls, unaligned. This subclass keeps its
pipeline, read thread and warm-up, and changes four things: depth streams at its own resolution
and is aligned onto the colour grid (``rs.align``) in the read thread, a read returns the colour,
the depth and the arrival time of one frameset together (the newest, without waiting for the
next), the read thread outlives a lost link
until it is stopped, and the device's serial number is taken as given (LeRobot's name lookup
reads a key its own device listing lacks, and takes an L515's alphanumeric serial number for a
name).

Importing this module imports LeRobot's camera: :mod:`hardware.real.realsense.camera` does so
only when it connects.
"""

from __future__ import annotations

import time
from types import ModuleType
from typing import Any

import numpy as np
from lerobot.cameras.configs import ColorMode
from lerobot.cameras.realsense import RealSenseCamera
from lerobot.cameras.realsense import RealSenseCameraConfig as LeRobotRealSenseConfig
from lerobot.utils.errors import DeviceNotConnectedError

POLL_MS = 100
"""How long the read thread waits for a frameset before it checks whether it is stopped, ms."""


class AlignedRealSenseCamera(RealSenseCamera):
    """A LeRobot RealSense camera streaming colour and depth, depth aligned to colour.

    Args:
        serial_number: the device to open.
        rs: the ``pyrealsense2`` module.
        color_size: colour stream ``(width, height)``, pixels.
        depth_size: depth stream ``(width, height)``, pixels.
        fps: the rate of both streams, Hz.
        warmup_s: how long :meth:`connect` streams before it returns, s.
    """

    def __init__(
        self,
        serial_number: str,
        rs: ModuleType,
        color_size: tuple[int, int],
        depth_size: tuple[int, int],
        fps: int,
        warmup_s: float,
    ) -> None:
        self._rs = rs
        self._depth_size = depth_size
        self._align: Any = None
        self._last_delivered: float | None = None
        super().__init__(
            LeRobotRealSenseConfig(
                serial_number_or_name=serial_number,
                fps=fps,
                width=color_size[0],
                height=color_size[1],
                color_mode=ColorMode.RGB,
                use_depth=True,
                warmup_s=warmup_s,
            )
        )

    def _find_serial_number_from_name(self, name: str) -> str:
        return name

    def _configure_rs_pipeline_config(self, rs_config: Any) -> None:
        rs = self._rs
        rs_config.enable_device(self.serial_number)
        rs_config.enable_stream(
            rs.stream.color, self.capture_width, self.capture_height, rs.format.rgb8, self.fps
        )
        rs_config.enable_stream(rs.stream.depth, *self._depth_size, rs.format.z16, self.fps)
        self._align = rs.align(rs.stream.color)

    def _read_from_hardware(self) -> Any:
        # LeRobot waits 10 s for a frameset, longer than its disconnect waits for this thread,
        # and gives up after 11 failures by raising in the thread; polling instead keeps the
        # thread alive through a lost link until it is stopped, and stops it promptly.
        stop = self.stop_event
        while stop is not None and not stop.is_set():
            try:
                ok, frames = self.rs_pipeline.try_wait_for_frames(timeout_ms=POLL_MS)
            except RuntimeError:  # a device that is gone raises where a stalled one times out
                stop.wait(POLL_MS / 1000.0)
                continue
            if ok and frames is not None:
                return self._align.process(frames)
        raise DeviceNotConnectedError(f"{self} is stopping")  # ends LeRobot's read loop

    def color_intrinsics(self) -> Any:
        """The colour stream's ``rs.intrinsics`` (aligned depth shares them)."""
        stream = self.rs_profile.get_stream(self._rs.stream.color)
        return stream.as_video_stream_profile().get_intrinsics()

    def depth_scale_m(self) -> float:
        """Metres per depth unit of the device's depth sensor."""
        return float(self.rs_profile.get_device().first_depth_sensor().get_depth_scale())

    def latest_frameset(
        self, max_age_s: float, fresh: bool
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """The colour, the aligned depth and the arrival time of the newest frameset.

        Args:
            max_age_s: how old the newest frameset may be; also how long to wait for one when
                none (with ``fresh``, none not returned before) has arrived.
            fresh: only a frameset this method has not returned before.

        Returns:
            (H, W, 3) uint8 RGB, (H, W) uint16 depth in device units (0: no return), and the
            ``time.perf_counter()`` at which the read thread received the frameset.

        Raises:
            TimeoutError: the newest frameset is older than ``max_age_s``, or none arrived.
            RuntimeError: the read thread has stopped.
        """
        deadline = time.perf_counter() + max_age_s
        while True:
            if self.thread is None or not self.thread.is_alive():
                raise RuntimeError(f"{self} read thread is not running")
            with self.frame_lock:
                color = self.latest_color_frame
                depth = self.latest_depth_frame
                arrived = self.latest_timestamp
                # a frameset stored after this sets the event after this clear
                self.new_frame_event.clear()
            if (
                color is not None
                and depth is not None
                and not (fresh and arrived == self._last_delivered)
            ):
                age_s = time.perf_counter() - arrived
                if age_s > max_age_s:
                    raise TimeoutError(f"{self} delivered no frame for {age_s:.2f} s")
                self._last_delivered = arrived
                return color, depth, arrived
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                raise TimeoutError(f"{self} delivered no frame within {max_age_s} s")
            self.new_frame_event.wait(timeout=remaining)
