"""An open RealSense device: LeRobot's camera streaming it, and what the device says of itself."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hardware.interfaces import CameraIntrinsics
from hardware.real.realsense.sdk import DeviceInfo, find_device, import_pyrealsense2, list_devices


@dataclass(frozen=True)
class StreamSettings:
    """What to open and how to stream it (the stream keys of the camera's config).

    Attributes:
        serial_number_or_name: the device (serial number or unique name); None: the first.
        color_size: colour ``(width, height)``, pixels.
        depth_size: depth ``(width, height)``, pixels.
        fps: the rate of both streams, Hz.
        warmup_s: how long opening streams before it returns, s.
    """

    serial_number_or_name: str | None
    color_size: tuple[int, int]
    depth_size: tuple[int, int]
    fps: int
    warmup_s: float


@dataclass(frozen=True)
class RealSenseStream:
    """A device streaming aligned colour and depth.

    Attributes:
        camera: LeRobot's camera, an
            :class:`~hardware.real.realsense.aligned_camera.AlignedRealSenseCamera`.
        device: which device it is.
        intrinsics: the colour stream's intrinsics, as the device reports them.
        depth_scale_m: metres per depth unit, as the device reports it.
    """

    camera: Any
    device: DeviceInfo
    intrinsics: CameraIntrinsics
    depth_scale_m: float

    def close(self) -> None:
        """Stop the streams and release the device."""
        _close(self.camera)


def open_stream(settings: StreamSettings) -> RealSenseStream:
    """Find the device, start its streams and warm up.

    Raises:
        RealSenseUnavailableError: pyrealsense2 is missing, or no such device is connected.
        ConnectionError: the device does not stream the requested modes.
    """
    rs = import_pyrealsense2()
    from hardware.real.realsense.aligned_camera import AlignedRealSenseCamera

    device = find_device(list_devices(rs), settings.serial_number_or_name)
    camera = AlignedRealSenseCamera(
        device.serial_number,
        rs,
        settings.color_size,
        settings.depth_size,
        settings.fps,
        settings.warmup_s,
    )
    try:
        camera.connect()
        intrinsics = camera.color_intrinsics()
        depth_scale_m = camera.depth_scale_m()
    except Exception as error:
        _close(camera)
        (cw, ch), (dw, dh) = settings.color_size, settings.depth_size
        raise ConnectionError(
            f"RealSense camera {device}: did not stream colour {cw}x{ch} and depth {dw}x{dh} at "
            f"{settings.fps} Hz ({one_line(error)}); `rs-enumerate-devices` lists the modes it "
            "supports"
        ) from None
    return RealSenseStream(
        camera,
        device,
        CameraIntrinsics(
            int(intrinsics.width),
            int(intrinsics.height),
            float(intrinsics.fx),
            float(intrinsics.fy),
            float(intrinsics.ppx),
            float(intrinsics.ppy),
        ),
        float(depth_scale_m),
    )


def _close(camera: Any) -> None:
    """Stop a LeRobot camera whatever state its connect left it in."""
    if camera.is_connected or camera.thread is not None:
        camera.disconnect()


def one_line(error: BaseException) -> str:
    """An error as ``Type: message`` on one line."""
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__
