"""A teleoperation device: the Protocol, the value of one reading and the config choice.

A device (two SpaceMice, the keyboard) is read once per control tick. Its reading is
device-neutral: per pad a normalised planar twist, a press level and whether the pad is enabled
(the deadman), plus the operator's events of the tick (stop, quit, and the controls of a
demonstration). What the values mean in metres per second and newtons is the control layer's
mapping (``control.teleop``); the hardware layer knows no limits.

Conventions: the twist is ``(x, y, yaw)`` in the table frame Σw (x right, y away from the arms'
bases, yaw counter-clockwise seen from above), each axis in [-1, 1] of full deflection; the
press level is in [0, 1], 0 lifts the pad.

Kinds register themselves on :class:`TeleopDeviceConfig` (a draccus choice type):
``keyboard`` (:mod:`hardware.teleop.keyboard`) and ``spacemouse``
(:mod:`hardware.real.spacemouse.device`).
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import draccus


class TeleopEvent(enum.Enum):
    """Something the operator asked for in one tick, besides moving the pads."""

    STOP = "stop"
    """Stop all motion now (the deadman is released)."""
    QUIT = "quit"
    """End the session; the pads are lifted."""
    REWRINKLE = "rewrinkle"
    """A demonstration's perturbation: re-wrinkle a flattened region now."""
    SUCCESS = "success"
    """End the demonstration in progress as a success."""
    FAILURE = "failure"
    """End the demonstration in progress as a failure."""


def _finite_in(value: float, low: float, high: float, name: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{name} must be finite and within [{low}, {high}], got {value}")
    return value


@dataclass(frozen=True)
class PadInput:
    """The operator's input for one pad in one tick.

    Attributes:
        twist: ``(x, y, yaw)`` normalised planar twist, each in [-1, 1] (see the module).
        press: press level in [0, 1]; 0 lifts the pad.
        enabled: whether the pad's deadman is held (False: the pad must not move).
    """

    twist: tuple[float, float, float] = (0.0, 0.0, 0.0)
    press: float = 0.0
    enabled: bool = False

    def __post_init__(self) -> None:
        twist = tuple(_finite_in(v, -1.0, 1.0, "twist") for v in self.twist)
        if len(twist) != 3:
            raise ValueError(f"twist must have 3 axes (x, y, yaw), got {len(twist)}")
        object.__setattr__(self, "twist", twist)
        object.__setattr__(self, "press", _finite_in(self.press, 0.0, 1.0, "press"))
        object.__setattr__(self, "enabled", bool(self.enabled))


@dataclass(frozen=True)
class TeleopReading:
    """One reading of a teleoperation device.

    Attributes:
        left: the left pad's input.
        right: the right pad's input.
        events: what the operator asked for in this tick besides motion.
        analog: True for continuous axes (a SpaceMouse: the mapping applies its dead zone and
            expo curve), False for discrete ones (keys: the values are used as they are).
        fault: what is wrong with the device ('' if nothing); a faulty reading enables no pad.
    """

    left: PadInput = field(default_factory=PadInput)
    right: PadInput = field(default_factory=PadInput)
    events: frozenset[TeleopEvent] = frozenset()
    analog: bool = False
    fault: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "events", frozenset(self.events))
        if self.fault:
            for side in ("left", "right"):
                pad = getattr(self, side)
                object.__setattr__(self, side, PadInput(pad.twist, pad.press, False))

    def pad(self, side: str) -> PadInput:
        """The input of the ``"left"`` or ``"right"`` pad."""
        if side not in ("left", "right"):
            raise ValueError(f"side must be 'left' or 'right', got {side!r}")
        return self.left if side == "left" else self.right


class TeleopDeviceError(ConnectionError):
    """A device that cannot be used; the message is one line saying what to do."""


@runtime_checkable
class TeleopDevice(Protocol):
    """An operator's input device, read once per control tick."""

    def connect(self) -> None:
        """Open the device; idempotent.

        Raises:
            TeleopDeviceError: the device is missing, busy or not permitted (one line).
        """

    def is_connected(self) -> bool:
        """Whether the device is open."""

    def read(self) -> TeleopReading:
        """The operator's input now; never raises (a lost device is a reading's ``fault``)."""

    def disconnect(self) -> None:
        """Close the device and restore what it changed (a terminal's mode); idempotent."""

    def describe(self) -> str:
        """What the operator needs to know to use it: the controls, which device is which."""

    def __enter__(self): ...

    def __exit__(self, exc_type, exc, tb) -> None: ...


Clock = Callable[[], float]
"""Monotonic time in seconds."""


@dataclass(frozen=True)
class TeleopDeviceConfig(draccus.ChoiceRegistry):
    """Base of the teleoperation devices; ``type`` names the registered kind."""

    def build(self, clock: Clock = time.monotonic) -> TeleopDevice:
        """The device this config describes (not yet connected).

        Args:
            clock: the time the device's readings are taken on (a held key's timing).
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement build()")
