"""Two SpaceMice, one per pad (``teleop.device.type: spacemouse``), read over HID.

The method's operator commands each pad with its own 3Dconnexion SpaceMouse. Each device is
opened through hidapi (the ``hid`` module of the ``hidapi`` package, an optional extra:
``pip install 'rtff[spacemouse]'``, imported only when the devices are opened) and read without
waiting: every report since the last tick is taken and the newest axes kept.

A device's reports are its six axes as signed 16-bit counts (report 1: translation x, y, z,
and on newer devices also the rotations; report 2: the rotations; report 3: the buttons'
bitmask). The counts become a normalised reading (:class:`SpaceMouseState`) in the table
frame's convention: x right, y forward (away from the operator), z up, yaw counter-clockwise
seen from above, each in [-1, 1] of ``full_scale`` counts (``axis_signs`` flips an axis). A pad
follows its device: the twist is ``(x, y, yaw)``, the press level is how far the cap is pushed
down, and the pad is enabled while the device's left button (the deadman) is held. The operator's
events (success, failure, re-wrinkle, quit) come from the terminal's keys when a key source is
given (:mod:`hardware.teleop.keymap`); ctrl-c always quits.

Which device is which: ``left`` and ``right`` each name a device by its HID path or serial
number; left unset, the two devices found are taken in the order of their paths (the first is
the left pad's). ``rtff teleop --spacemouse --list`` lists what is connected.
"""

from __future__ import annotations

import contextlib
import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from hardware.interfaces import ConnectionContext
from hardware.teleop.device import (
    Clock,
    PadInput,
    TeleopDeviceConfig,
    TeleopDeviceError,
    TeleopEvent,
    TeleopReading,
)
from hardware.teleop.keymap import EVENT_KEYS
from hardware.teleop.keys import KeySource, TerminalKeys

VENDOR_3DCONNEXION = 0x256F
VENDOR_LOGITECH = 0x046D
LOGITECH_SPACEMICE = frozenset(
    {0xC603, 0xC605, 0xC606, 0xC621, 0xC623, 0xC625, 0xC626, 0xC627, 0xC628, 0xC629, 0xC62B}
)
"""3Dconnexion devices sold under Logitech's vendor id (SpaceNavigator, SpaceMouse Pro, ...)."""
INSTALL_HINT = "pip install 'rtff[spacemouse]'"
UDEV_HINT = (
    'add the udev rules KERNEL=="hidraw*", ATTRS{idVendor}=="256f", MODE="0660", '
    'GROUP="plugdev" (and the same for 046d) to /etc/udev/rules.d/99-spacemouse.rules, run sudo '
    "udevadm control --reload-rules && sudo udevadm trigger, replug, and join plugdev (see "
    "docs: teleop)"
)
_REPORT_BYTES = 64
_AXES = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class SpaceMouseState:
    """One SpaceMouse's latest normalised reading (see the module for the axes).

    Attributes:
        axes: ``(x, y, z, roll, pitch, yaw)``, each in [-1, 1].
        buttons: the buttons held, by index (0: left, 1: right).
    """

    axes: tuple[float, float, float, float, float, float] = (0.0,) * 6
    buttons: frozenset[int] = frozenset()

    def pad_input(self) -> PadInput:
        """The pad this device commands: twist ``(x, y, yaw)``, press = push down, deadman = 0."""
        x, y, z, _, _, yaw = self.axes
        return PadInput((x, y, yaw), max(0.0, -z), 0 in self.buttons)


@TeleopDeviceConfig.register_subclass("spacemouse")
@dataclass(frozen=True)
class SpaceMouseConfig(TeleopDeviceConfig):
    """Two SpaceMice, one per pad.

    Attributes:
        left: the left pad's device, by HID path or serial number; None: the first found.
        right: the right pad's device, by HID path or serial number; None: the second found.
        full_scale: counts of full deflection (the devices report up to about 350).
        axis_signs: sign applied to each raw axis ``(x, y, z, roll, pitch, yaw)`` to give the
            module's convention (the HID reports have y towards the operator, z and yaw down).
        event_keys: take the operator's events from the terminal's keys (needs a terminal).
    """

    left: str | None = None
    right: str | None = None
    full_scale: float = 350.0
    axis_signs: tuple[int, int, int, int, int, int] = (1, -1, -1, 1, 1, -1)
    event_keys: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.full_scale) and self.full_scale > 0):
            raise ValueError(f"full_scale must be finite and > 0, got {self.full_scale}")
        signs = tuple(int(s) for s in self.axis_signs)
        if len(signs) != 6 or any(s not in (-1, 1) for s in signs):
            raise ValueError(f"axis_signs must be six values of 1 or -1, got {self.axis_signs}")
        object.__setattr__(self, "axis_signs", signs)
        if self.left is not None and self.left == self.right:
            raise ValueError(f"left and right must name two devices, both are {self.left!r}")

    def build(self, clock: Clock = time.monotonic) -> SpaceMousePair:  # noqa: D102
        return SpaceMousePair(self, events=TerminalKeys() if self.event_keys else None)


def import_hid() -> ModuleType:
    """The ``hid`` module of hidapi.

    Raises:
        TeleopDeviceError: hidapi is not installed (says what to install).
    """
    try:
        import hid
    except ImportError:
        raise TeleopDeviceError(
            f"SpaceMouse teleoperation needs hidapi, which is not installed: {INSTALL_HINT}"
        ) from None
    return hid


def _text(value: Any) -> str:
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    return "" if value is None else str(value)


@dataclass(frozen=True)
class SpaceMouseInfo:
    """A connected SpaceMouse as HID enumerates it.

    Attributes:
        path: its HID path (what ``open_path`` takes).
        serial: its serial number ('' if it reports none).
        product: its product name.
        vendor_id: its USB vendor id.
        product_id: its USB product id.
    """

    path: bytes
    serial: str
    product: str
    vendor_id: int
    product_id: int

    def matches(self, name: str) -> bool:
        """Whether ``name`` is this device's path or serial number."""
        return name in (_text(self.path), self.serial)

    def __str__(self) -> str:
        serial = f", serial {self.serial}" if self.serial else ""
        return (
            f"{self.product or 'SpaceMouse'} ({self.vendor_id:04x}:{self.product_id:04x}) at "
            f"{_text(self.path)}{serial}"
        )


def _is_spacemouse(info: dict) -> bool:
    vendor, product = info.get("vendor_id", 0), info.get("product_id", 0)
    if vendor != VENDOR_3DCONNEXION and not (
        vendor == VENDOR_LOGITECH and product in LOGITECH_SPACEMICE
    ):
        return False
    # a receiver or a wireless device enumerates several interfaces; the axes are the
    # multi-axis controller's (generic desktop page 1, usage 8) where the backend tells
    page, usage = info.get("usage_page", 0), info.get("usage", 0)
    return page in (0, 1) and usage in (0, 8)


def list_spacemice(hid: ModuleType | None = None) -> list[SpaceMouseInfo]:
    """The SpaceMice connected, in the order of their paths.

    Raises:
        TeleopDeviceError: hidapi is not installed.
    """
    hid = hid or import_hid()
    found = {}
    for info in hid.enumerate(0, 0):
        if _is_spacemouse(info):
            path = info["path"] if isinstance(info["path"], bytes) else str(info["path"]).encode()
            found[path] = SpaceMouseInfo(
                path,
                _text(info.get("serial_number")),
                _text(info.get("product_string")),
                int(info["vendor_id"]),
                int(info["product_id"]),
            )
    return [found[path] for path in sorted(found)]


def choose_pair(
    found: Sequence[SpaceMouseInfo], left: str | None, right: str | None
) -> tuple[SpaceMouseInfo, SpaceMouseInfo]:
    """The left and right pads' devices among those ``found`` (see the module).

    Raises:
        TeleopDeviceError: fewer than two devices, or a named one is not connected (lists them).
    """
    listed = "; ".join(str(info) for info in found) or "none"
    if len(found) < 2:
        raise TeleopDeviceError(
            f"SpaceMouse teleoperation needs two SpaceMice, found {len(found)}: {listed}"
        )
    chosen = {}
    for side, name in (("left", left), ("right", right)):
        if name is None:
            continue
        match = [info for info in found if info.matches(name)]
        if not match:
            raise TeleopDeviceError(
                f"teleop.device.{side}: no SpaceMouse with path or serial {name!r}; "
                f"connected: {listed}"
            )
        chosen[side] = match[0]
    rest = [info for info in found if info not in chosen.values()]
    for side in ("left", "right"):
        if side not in chosen:
            chosen[side] = rest.pop(0)
    if chosen["left"] == chosen["right"]:
        raise TeleopDeviceError(f"left and right name the same SpaceMouse: {chosen['left']}")
    return chosen["left"], chosen["right"]


class SpaceMouseReader:
    """One open SpaceMouse: drains its reports and keeps its latest state.

    Args:
        device: the open hidapi device (``read`` returns a report's bytes, [] when none waits).
        config: scale and signs of the axes.
    """

    def __init__(self, device: Any, config: SpaceMouseConfig) -> None:
        self.device = device
        self.config = config
        self._counts = [0] * 6
        self._buttons = 0

    def poll(self) -> SpaceMouseState:
        """Take every report waiting; the latest state.

        Raises:
            OSError: the device was lost.
        """
        while True:
            report = self.device.read(_REPORT_BYTES)
            if not report:
                break
            self._take(bytes(report))
        scale, signs = self.config.full_scale, self.config.axis_signs
        axes = tuple(
            max(-1.0, min(1.0, sign * count / scale))
            for sign, count in zip(signs, self._counts, strict=True)
        )
        buttons = frozenset(i for i in range(32) if self._buttons >> i & 1)
        return SpaceMouseState(axes, buttons)

    def _take(self, report: bytes) -> None:
        kind, body = report[0], report[1:]
        if kind == 1 and len(body) >= 12:
            self._counts = list(struct.unpack("<6h", body[:12]))
        elif kind == 1 and len(body) >= 6:
            self._counts[0:3] = struct.unpack("<3h", body[:6])
        elif kind == 2 and len(body) >= 6:
            self._counts[3:6] = struct.unpack("<3h", body[:6])
        elif kind == 3:
            self._buttons = int.from_bytes(body[:4], "little")


class SpaceMousePair(ConnectionContext):
    """Two SpaceMice as one :class:`~hardware.teleop.device.TeleopDevice` (see the module).

    Args:
        config: which device is which, scale and signs.
        events: where the operator's event keys come from; None: no events but ctrl-c.
        hid: the hidapi module (default: imported on :meth:`connect`).
    """

    def __init__(
        self,
        config: SpaceMouseConfig,
        events: KeySource | None = None,
        hid: ModuleType | None = None,
    ) -> None:
        self.config = config
        self.events = events
        self.hid = hid
        self.devices: tuple[SpaceMouseInfo, SpaceMouseInfo] | None = None
        self._readers: list[SpaceMouseReader] = []
        self._fault = ""

    def connect(self) -> None:  # noqa: D102
        if self._readers:
            return
        hid = self.hid = self.hid or import_hid()
        self.devices = choose_pair(list_spacemice(hid), self.config.left, self.config.right)
        try:
            for info in self.devices:
                self._readers.append(SpaceMouseReader(_open(hid, info), self.config))
            if self.events is not None:
                self.events.connect()
        except BaseException:
            self.disconnect()
            raise
        self._fault = ""

    def is_connected(self) -> bool:  # noqa: D102
        return len(self._readers) == 2

    def read(self) -> TeleopReading:  # noqa: D102
        if not self.is_connected():
            return TeleopReading(fault="the SpaceMice are not connected")
        events = frozenset()
        if self.events is not None:
            events = frozenset(
                TeleopEvent(EVENT_KEYS[key]) for key in self.events.pressed() if key in EVENT_KEYS
            )
        if self._fault:
            return TeleopReading(events=events, analog=True, fault=self._fault)
        try:
            left, right = (reader.poll() for reader in self._readers)
        except OSError as error:  # a device unplugged: a fault, never an exception of a tick
            self._fault = f"a SpaceMouse was lost ({error}); replug it and restart"
            return TeleopReading(events=events, analog=True, fault=self._fault)
        return TeleopReading(left.pad_input(), right.pad_input(), events, analog=True)

    def disconnect(self) -> None:  # noqa: D102
        for reader in self._readers:
            with contextlib.suppress(OSError):
                reader.device.close()
        self._readers = []
        if self.events is not None:
            self.events.disconnect()

    def describe(self) -> str:  # noqa: D102
        left, right = self.devices or ("not connected", "not connected")
        return (
            f"SpaceMice: left pad {left}; right pad {right}\n"
            "  each: push/pull = planar twist, twist the cap = yaw, push the cap down = press "
            "force, hold the left button = deadman\n"
            "  keys: enter success, backspace failure, r re-wrinkle, esc or ctrl-c quit"
        )


def _open(hid: ModuleType, info: SpaceMouseInfo) -> Any:
    """``info``'s device, opened for reads that never wait.

    Raises:
        TeleopDeviceError: the device cannot be opened (permission: the udev rule to add).
    """
    import os

    device = hid.device()
    try:
        device.open_path(info.path)
    except OSError as error:
        path = _text(info.path)
        if path.startswith("/dev/") and not os.access(path, os.R_OK | os.W_OK):
            raise TeleopDeviceError(f"permission denied opening {info}; {UDEV_HINT}") from None
        raise TeleopDeviceError(
            f"cannot open {info} ({error}): another program (spacenavd, 3DxWare) may hold it, "
            f"or the user may not read it; {UDEV_HINT}"
        ) from None
    device.set_nonblocking(1)
    return device
