"""The pyrealsense2 SDK, imported on demand, and the devices it sees."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType

from hardware.real.realsense.errors import INSTALL_HINT, RealSenseUnavailableError

SETUP_HINT = (
    "check the USB 3 cable and the udev rules (README, 'RealSense RGB-D camera'), "
    "then run `rs-enumerate-devices`"
)


def import_pyrealsense2() -> ModuleType:
    """The ``pyrealsense2`` module.

    Raises:
        RealSenseUnavailableError: it is not installed (the message says how to install it).
    """
    try:
        return importlib.import_module("pyrealsense2")
    except ImportError as error:
        raise RealSenseUnavailableError(
            f"the RealSense camera needs pyrealsense2, which is not installed ({error}): "
            f"{INSTALL_HINT}"
        ) from None


@dataclass(frozen=True)
class DeviceInfo:
    """A connected RealSense device.

    Attributes:
        name: its product name, e.g. ``Intel RealSense L515``.
        serial_number: its serial number (digits on a D4xx, letters and digits on an L515).
    """

    name: str
    serial_number: str

    def __str__(self) -> str:
        return f"{self.name} (serial {self.serial_number})"


def list_devices(rs: ModuleType) -> list[DeviceInfo]:
    """The RealSense devices the SDK sees now."""
    return [
        DeviceInfo(
            str(device.get_info(rs.camera_info.name)),
            str(device.get_info(rs.camera_info.serial_number)),
        )
        for device in rs.context().query_devices()
    ]


def find_device(devices: list[DeviceInfo], serial_number_or_name: str | None) -> DeviceInfo:
    """The device a config names: by serial number, else by unique name; None: the first.

    Raises:
        RealSenseUnavailableError: none is connected, none matches, or a name matches several
            (the message lists what was found).
    """
    if not devices:
        raise RealSenseUnavailableError(f"no RealSense device is connected: {SETUP_HINT}")
    if serial_number_or_name is None:
        return devices[0]
    wanted = str(serial_number_or_name).strip()
    by_serial = [d for d in devices if d.serial_number == wanted]
    if by_serial:
        return by_serial[0]
    by_name = [d for d in devices if d.name == wanted]
    found = ", ".join(str(d) for d in devices)
    if len(by_name) > 1:
        raise RealSenseUnavailableError(
            f"camera.serial_number_or_name: several devices are named {wanted!r} ({found}); "
            "give the serial number instead"
        )
    if not by_name:
        raise RealSenseUnavailableError(
            f"camera.serial_number_or_name: no RealSense device {wanted!r} is connected; "
            f"found: {found}"
        )
    return by_name[0]
