"""Key sources for keyboard teleoperation: a terminal in cbreak mode, or a scripted key stream.

A :class:`KeySource` hands out the names of the keys pressed since it was last asked, without
waiting. Names are those of :mod:`hardware.teleop.keymap`: a printable character as typed, or
``tab``, ``space``, ``enter``, ``backspace``, ``esc``. A terminal reports key presses only,
never releases; a held key repeats at the terminal's auto-repeat rate, which is how the keyboard
device tells a held key (:mod:`hardware.teleop.keyboard`).

A key script (:func:`read_key_script`) replays presses at given times, so that teleoperation
runs without a terminal (tests, scripted sessions). Its lines are ``TIME KEY [HOLD]``: ``KEY``
pressed ``TIME`` seconds after the source is first read (the session's first tick); with
``HOLD`` it repeats every :data:`REPEAT_S` until ``TIME + HOLD`` as a held key does; ``#``
starts a comment.
"""

from __future__ import annotations

import math
import os
import select
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, TextIO, runtime_checkable

from hardware.interfaces import ConnectionContext
from hardware.teleop.device import TeleopDeviceError

REPEAT_S = 0.03
"""Interval of a held key's repeats in a script (a terminal's auto-repeat rate, about 33 Hz)."""
NAMED_KEYS = {"\t": "tab", " ": "space", "\n": "enter", "\r": "enter", "\x7f": "backspace"}
NAMED_KEYS["\x08"] = "backspace"
KEY_NAMES = frozenset(NAMED_KEYS.values()) | {"esc"}
"""The names of the keys that are not printable characters."""


@runtime_checkable
class KeySource(Protocol):
    """Where key presses come from."""

    def connect(self) -> None:
        """Start listening; idempotent."""

    def is_connected(self) -> bool:
        """Whether it listens."""

    def pressed(self) -> list[str]:
        """The keys pressed since the last call, in order; never blocks."""

    def disconnect(self) -> None:
        """Stop listening and restore what was changed; idempotent."""


def key_names(data: str) -> list[str]:
    """The key names of the characters a terminal sent.

    An escape character alone is ``esc``; one that starts a sequence (an arrow or function key,
    ``ESC [ ...`` or ``ESC O ...``) is dropped with its sequence. Other control characters are
    dropped.
    """
    names: list[str] = []
    i = 0
    while i < len(data):
        char = data[i]
        if char == "\x1b":
            if i + 1 < len(data) and data[i + 1] in "[O":
                i += 2
                while i < len(data) and not (data[i].isalpha() or data[i] == "~"):
                    i += 1
                i += 1
                continue
            names.append("esc")
        elif char in NAMED_KEYS:
            names.append(NAMED_KEYS[char])
        elif char.isprintable():
            names.append(char)
        i += 1
    return names


class TerminalKeys(ConnectionContext):
    """Key presses from a terminal, read without waiting.

    :meth:`connect` puts the terminal in cbreak mode (keys arrive as they are pressed, without
    echo; ctrl-c still interrupts) and :meth:`disconnect` restores its mode.

    Args:
        stream: the terminal's input (default: standard input).

    Raises:
        TeleopDeviceError: on :meth:`connect`, when ``stream`` is not a terminal.
    """

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream
        self._saved: list | None = None
        self._fd: int | None = None

    def connect(self) -> None:  # noqa: D102
        import termios
        import tty

        if self._fd is not None:
            return
        stream = self.stream or sys.stdin
        if not stream.isatty():
            raise TeleopDeviceError(
                "teleoperation reads the operator's keys from a terminal, and standard input is "
                "not one; run it in a terminal, give the keyboard a key script (--keys FILE), or "
                "read no keys beside the SpaceMice (--set teleop.device.event_keys=false)"
            )
        fd = stream.fileno()
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        self._fd = fd

    def is_connected(self) -> bool:  # noqa: D102
        return self._fd is not None

    def pressed(self) -> list[str]:  # noqa: D102
        if self._fd is None:
            return []
        data = b""
        while select.select([self._fd], [], [], 0.0)[0]:
            chunk = os.read(self._fd, 1024)
            if not chunk:
                break
            data += chunk
        return key_names(data.decode(errors="ignore"))

    def disconnect(self) -> None:  # noqa: D102
        import termios

        if self._fd is not None and self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
        self._fd = None
        self._saved = None


@dataclass(frozen=True)
class KeyPress:
    """One press of a key script.

    Attributes:
        time_s: when, seconds after the source is first read.
        key: the key's name.
    """

    time_s: float
    key: str


def _check_key(key: str, where: str) -> str:
    if len(key) == 1 and key.isprintable() and key != " ":
        return key
    if key.lower() in KEY_NAMES:
        return key.lower()
    raise ValueError(
        f"{where}: unknown key {key!r}; a printable character or one of "
        f"{', '.join(sorted(KEY_NAMES))}"
    )


def parse_key_script(text: str, source: str = "key script") -> list[KeyPress]:
    """The presses of a key script's text (see the module), in time order.

    Raises:
        ValueError: a line that is not ``TIME KEY [HOLD]`` with times >= 0 (names the line).
    """
    presses: list[KeyPress] = []
    for number, line in enumerate(text.splitlines(), start=1):
        parts = line.split("#", 1)[0].split()
        if not parts:
            continue
        where = f"{source} line {number}"
        if len(parts) not in (2, 3):
            raise ValueError(f"{where}: expected TIME KEY [HOLD], got {line.strip()!r}")
        try:
            numbers = [float(parts[0])] + ([float(parts[2])] if len(parts) == 3 else [])
        except ValueError:
            raise ValueError(
                f"{where}: TIME and HOLD must be numbers, got {line.strip()!r}"
            ) from None
        if not all(math.isfinite(v) and v >= 0 for v in numbers):
            raise ValueError(f"{where}: TIME and HOLD must be finite and >= 0, got {numbers}")
        key = _check_key(parts[1], where)
        start = numbers[0]
        repeats = int(numbers[1] / REPEAT_S) if len(numbers) == 2 else 0
        presses.extend(KeyPress(start + k * REPEAT_S, key) for k in range(repeats + 1))
    return sorted(presses, key=lambda press: press.time_s)


def read_key_script(path: str | Path) -> list[KeyPress]:
    """The presses of a key script file.

    Raises:
        FileNotFoundError: no such file.
        ValueError: a malformed line (see :func:`parse_key_script`).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"key script {path} does not exist")
    return parse_key_script(path.read_text(), str(path))


class ScriptedKeys(ConnectionContext):
    """Replays a key script on a clock: each press is handed out once its time has come.

    Args:
        presses: the presses, in time order.
        clock: monotonic time in seconds; the script's time 0 is the clock at the first
            :meth:`pressed` after :meth:`connect`.
    """

    def __init__(
        self, presses: Sequence[KeyPress], clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.presses = list(presses)
        self.clock = clock
        self._connected = False
        self._start: float | None = None
        self._next = 0

    @property
    def finished(self) -> bool:
        """Whether every press has been handed out."""
        return self._next >= len(self.presses)

    def connect(self) -> None:  # noqa: D102
        if not self._connected:
            self._connected = True
            self._start = None
            self._next = 0

    def is_connected(self) -> bool:  # noqa: D102
        return self._connected

    def pressed(self) -> list[str]:  # noqa: D102
        if not self._connected:
            return []
        if self._start is None:
            self._start = self.clock()
        now = self.clock() - self._start
        due = []
        while self._next < len(self.presses) and self.presses[self._next].time_s <= now + 1e-9:
            due.append(self.presses[self._next].key)
            self._next += 1
        return due

    def disconnect(self) -> None:  # noqa: D102
        self._connected = False
