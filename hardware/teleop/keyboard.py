"""Keyboard teleoperation (``teleop.device.type: keyboard``): two pads from one keyboard.

The layout is :data:`hardware.teleop.keymap.LAYOUT`. A terminal reports presses, not releases,
so a motion key counts as held for ``key_hold_s`` after its last press; held down, it repeats
at the terminal's auto-repeat rate and the pad moves on. Set ``key_hold_s`` just above the
keyboard's auto-repeat delay: shorter and a held key stutters at its start, longer and a pad
runs on that much after the key is let go. A plain key moves at ``speed`` of full deflection,
with shift at full deflection.

The deadman is a toggle (``tab``): a terminal cannot tell that a key is still down. ``space``
stops everything and turns the deadman off. Each pad's press toggles (``z``, ``m``) at its force
level, a fraction of the mapping's force range changed in steps of ``force_step``.

Keys come from the terminal (:class:`~hardware.teleop.keys.TerminalKeys`), or from a key script
when ``script`` names one (:mod:`hardware.teleop.keys`), which needs no terminal.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

from hardware.interfaces import ConnectionContext
from hardware.teleop.device import (
    Clock,
    PadInput,
    TeleopDeviceConfig,
    TeleopEvent,
    TeleopReading,
)
from hardware.teleop.keymap import (
    ENABLE_KEY,
    EVENT_KEYS,
    FORCE_KEYS,
    LAYOUT,
    MOTION_KEYS,
    PRESS_KEYS,
    STOP_KEY,
)
from hardware.teleop.keys import KeySource, ScriptedKeys, TerminalKeys, read_key_script

_SIDES = ("left", "right")


@TeleopDeviceConfig.register_subclass("keyboard")
@dataclass(frozen=True)
class KeyboardConfig(TeleopDeviceConfig):
    """The keyboard device.

    Attributes:
        key_hold_s: a motion key counts as held this long after its last press, s.
        speed: deflection of a plain motion key, in (0, 1] (shift: 1).
        force_level: each pad's press level at the start, in (0, 1].
        force_step: change of a press level per force key, in (0, 1].
        script: a key script to replay instead of reading the terminal (see
            :mod:`hardware.teleop.keys`); None reads the terminal.
    """

    key_hold_s: float = 0.6
    speed: float = 0.5
    force_level: float = 0.4
    force_step: float = 0.1
    script: Path | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.key_hold_s) and self.key_hold_s > 0):
            raise ValueError(f"key_hold_s must be finite and > 0, got {self.key_hold_s}")
        for name in ("speed", "force_level", "force_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= 1):
                raise ValueError(f"{name} must lie in (0, 1], got {value}")

    def build(self, clock: Clock = time.monotonic) -> KeyboardTeleop:  # noqa: D102
        if self.script is not None:
            source: KeySource = ScriptedKeys(read_key_script(self.script), clock)
        else:
            source = TerminalKeys()
        return KeyboardTeleop(self, source, clock)


class KeyboardTeleop(ConnectionContext):
    """Both pads from key presses (see the module); a :class:`~hardware.teleop.device.TeleopDevice`.

    Args:
        config: timing, speed and force steps.
        source: where the key presses come from.
        clock: monotonic time in seconds (a held key's timing).
    """

    def __init__(self, config: KeyboardConfig, source: KeySource, clock: Clock = time.monotonic):
        self.config = config
        self.source = source
        self.clock = clock
        self.enabled = False
        self.pressing = {side: False for side in _SIDES}
        self.levels = {side: config.force_level for side in _SIDES}
        self._held: dict[str, tuple[float, float]] = {}  # key -> (last press, deflection)

    def connect(self) -> None:  # noqa: D102
        self.source.connect()

    def is_connected(self) -> bool:  # noqa: D102
        return self.source.is_connected()

    def disconnect(self) -> None:  # noqa: D102
        self.source.disconnect()

    def describe(self) -> str:  # noqa: D102
        return LAYOUT

    def read(self) -> TeleopReading:  # noqa: D102
        events: set[TeleopEvent] = set()
        now = self.clock()
        for key in self.source.pressed():
            self._press(key, now, events)
        twists = {side: [0.0, 0.0, 0.0] for side in _SIDES}
        for key, (pressed_at, deflection) in list(self._held.items()):
            if now - pressed_at > self.config.key_hold_s:
                del self._held[key]
                continue
            side, axis, sign = MOTION_KEYS[key]
            twists[side][axis] = max(-1.0, min(1.0, twists[side][axis] + sign * deflection))
        pads = {
            side: PadInput(
                tuple(twists[side]),
                self.levels[side] if self.pressing[side] else 0.0,
                self.enabled,
            )
            for side in _SIDES
        }
        return TeleopReading(pads["left"], pads["right"], frozenset(events), analog=False)

    def _press(self, key: str, now: float, events: set[TeleopEvent]) -> None:
        lower = key.lower()
        if lower in MOTION_KEYS:
            deflection = 1.0 if key != lower else self.config.speed
            self._held[lower] = (now, deflection)
        elif lower in PRESS_KEYS:
            side = PRESS_KEYS[lower]
            self.pressing[side] = not self.pressing[side]
        elif key in FORCE_KEYS:
            side, sign = FORCE_KEYS[key]
            step = self.config.force_step
            self.levels[side] = min(1.0, max(step, self.levels[side] + sign * step))
        elif key == ENABLE_KEY:
            self.enabled = not self.enabled
            self._held.clear()
        if key == STOP_KEY:
            self.enabled = False
            self._held.clear()
        if key in EVENT_KEYS:
            events.add(TeleopEvent(EVENT_KEYS[key]))
