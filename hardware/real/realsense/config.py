"""The RealSense camera's config (``cell.camera.type: realsense``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hardware.cell import CameraDriverConfig
from hardware.interfaces import RgbdCamera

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
        from hardware.real.realsense.camera import RealSenseRgbdCamera

        return RealSenseRgbdCamera(self)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
