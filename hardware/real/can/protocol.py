"""The cell's CAN protocol: the messages of ``rtff_cell.dbc`` (cantools), protected end to end.

Every message carries a 4-bit alive counter (+1 per frame of that message, modulo 16) and a CRC-8
SAE J1850 checksum in its last byte, computed over the identifier's two bytes (little endian) and
data bytes 0-6 (see the DBC's comment). :meth:`CellProtocol.encode` fills both in;
:meth:`CellProtocol.decode` refuses a frame whose identifier, length or checksum is wrong
(:class:`FrameError`), and :class:`AliveCounter` judges the counters of one message's frames.

Signals are encoded with the DBC's scaling; a value outside a signal's range is saturated to it
(a measured force beyond the range still reads beyond any force limit), so encoding never fails on
a value. The state of one arm travels in four frames of one controller cycle (``POS``, ``ROT``,
``FORCE``, ``TORQUE``); :class:`ArmStateAssembler` joins the latest of each.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import cantools
import numpy as np

from hardware.interfaces import ARM_SIDES, ArmState

DBC_PATH = Path(str(resources.files("hardware.real.can") / "rtff_cell.dbc"))
"""The protocol's DBC file (package data)."""

COUNTER_MODULO = 16
_CRC_POLY = 0x1D


class Mode(enum.IntEnum):
    """What a pad does with its command (the ``Mode`` signal)."""

    HOVER = 0
    PRESS = 1
    LIFT = 2


class HostState(enum.IntEnum):
    """The host's state in its heartbeat."""

    IDLE = 0
    RUNNING = 1
    SAFE = 2
    SHUTDOWN = 3


class ControllerState(enum.IntEnum):
    """The controller's state in its status."""

    READY = 0
    RUNNING = 1
    HOLDING = 2
    FAULT = 3


class FaultCode(enum.IntEnum):
    """The controller's fault codes (``CTRL_STATUS.FaultCode``)."""

    NONE = 0
    COMMAND_TIMEOUT = 1
    HOST_HEARTBEAT_LOST = 2
    COMMAND_ERRORS = 3
    FORCE_LIMIT = 4
    WORKSPACE_LIMIT = 5
    DRIVE_FAULT = 6
    ESTOP = 7
    OVERTEMPERATURE = 8


def fault_name(code: int) -> str:
    """The name of a fault code, or ``UNKNOWN_<code>`` for one the DBC does not list."""
    try:
        return FaultCode(code).name
    except ValueError:
        return f"UNKNOWN_{code}"


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ _CRC_POLY) if crc & 0x80 else (crc << 1)
            crc &= 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc8(data: bytes) -> int:
    """CRC-8 SAE J1850 of ``data`` (polynomial 0x1D, initial value 0xFF, final XOR 0xFF)."""
    crc = 0xFF
    for byte in data:
        crc = _CRC_TABLE[crc ^ byte]
    return crc ^ 0xFF


def frame_checksum(frame_id: int, data: bytes) -> int:
    """The checksum of a frame: CRC-8 over the identifier's two bytes and data bytes 0-6."""
    return crc8(frame_id.to_bytes(2, "little") + bytes(data[:7]))


class FrameError(ValueError):
    """A frame that fails the protocol's checks (unknown identifier, length, checksum)."""


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    Attributes:
        name: the message's name in the DBC.
        signals: its signals in physical units (counter and checksum excluded).
        counter: its alive counter.
    """

    name: str
    signals: Mapping[str, float]
    counter: int


class AliveCounter:
    """Judges the alive counters of one message's frames, as they arrive.

    The step from the previous counter, modulo 16, is 1 for the next frame, 2 to 8 when frames
    were lost in between (loss is judged by the receiver's timeouts, not here), 0 for a repeated
    frame and 9 to 15 for one older than the last (reordered or delayed): those two are errors
    and the frame is to be discarded. The first frame is always accepted, and so is the first one
    after a gap longer than ``MAX_STEP`` cycles, when the counter may have wrapped: the counter
    starts again from it and the frames lost are estimated from the gap.

    Args:
        cycle_s: the message's cycle time, s; None: never resynchronise on a gap.
    """

    MAX_STEP = 8

    def __init__(self, cycle_s: float | None = None) -> None:
        self.cycle_s = cycle_s
        self.last: int | None = None
        self.last_s: float | None = None
        self.lost = 0

    def accept(self, counter: int, received_s: float | None = None) -> bool:
        """Whether a frame with ``counter``, received at ``received_s``, is new (then the last)."""
        if self.last is not None:
            gap = self._gap_cycles(received_s)
            if gap is not None and gap > self.MAX_STEP:
                self.lost += gap - 1
            else:
                step = (counter - self.last) % COUNTER_MODULO
                if step == 0 or step > self.MAX_STEP:
                    return False
                self.lost += step - 1
        self.last, self.last_s = counter, received_s
        return True

    def _gap_cycles(self, received_s: float | None) -> int | None:
        """Cycles since the last frame accepted, when both times and the cycle are known."""
        if self.cycle_s is None or received_s is None or self.last_s is None:
            return None
        return round((received_s - self.last_s) / self.cycle_s)


class CellProtocol:
    """Encodes and decodes the cell's messages.

    Args:
        dbc_path: the DBC file (default: the shipped :data:`DBC_PATH`).
    """

    def __init__(self, dbc_path: Path = DBC_PATH) -> None:
        self.database = cantools.database.load_file(str(dbc_path))
        self._by_id = {m.frame_id: m for m in self.database.messages}
        self._by_name = {m.name: m for m in self.database.messages}
        self._ranges = {
            m.name: {
                s.name: (s.minimum, s.maximum)
                for s in m.signals
                if s.name not in ("Counter", "Checksum")
            }
            for m in self.database.messages
        }

    def cycle_s(self, name: str) -> float | None:
        """The cycle time of message ``name``, s (None for one sent on events only)."""
        cycle_ms = self._message(name).cycle_time
        return cycle_ms / 1000.0 if cycle_ms else None

    def frame_id(self, name: str) -> int:
        """The identifier of message ``name``."""
        return self._message(name).frame_id

    def names(self) -> tuple[str, ...]:
        """The messages' names."""
        return tuple(self._by_name)

    def signal_range(self, name: str, signal: str) -> tuple[float, float]:
        """``(minimum, maximum)`` of a signal in physical units."""
        return self._ranges[name][signal]

    def encode(self, name: str, signals: Mapping[str, float], counter: int) -> tuple[int, bytes]:
        """``(identifier, data)`` of a frame of message ``name``.

        Values outside a signal's range are saturated to it; a signal left out is 0.

        Raises:
            KeyError: an unknown message or signal.
        """
        message = self._message(name)
        values = {}
        for signal, (low, high) in self._ranges[name].items():
            value = float(signals.get(signal, 0.0))
            values[signal] = 0.0 if math.isnan(value) else min(max(value, low), high)
        unknown = set(signals) - set(values)
        if unknown:
            raise KeyError(f"{name} has no signal {sorted(unknown)}")
        values["Counter"] = counter % COUNTER_MODULO
        values["Checksum"] = 0
        data = bytearray(message.encode(values, scaling=True, strict=False))
        data[7] = frame_checksum(message.frame_id, data)
        return message.frame_id, bytes(data)

    def decode(self, frame_id: int, data: bytes) -> Frame:
        """The frame ``(identifier, data)``, checked.

        Raises:
            FrameError: an identifier the protocol does not know, a wrong length or checksum.
        """
        message = self._by_id.get(frame_id)
        if message is None:
            raise FrameError(f"unknown frame identifier 0x{frame_id:03X}")
        if len(data) != message.length:
            raise FrameError(f"{message.name}: {len(data)} data bytes, expected {message.length}")
        if data[7] != frame_checksum(frame_id, data):
            raise FrameError(f"{message.name}: wrong checksum")
        values = message.decode(bytes(data), decode_choices=False, scaling=True)
        counter = int(values.pop("Counter"))
        values.pop("Checksum")
        return Frame(message.name, values, counter)

    def _message(self, name: str):
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"the protocol has no message {name!r}") from None


@functools.cache
def shipped_protocol() -> CellProtocol:
    """The protocol of the shipped DBC, loaded once."""
    return CellProtocol()


STATE_PARTS = ("POS", "ROT", "FORCE", "TORQUE")
"""The four messages that carry one arm's state, sent together every controller cycle."""


def side_suffix(side: str) -> str:
    """``LEFT`` or ``RIGHT``: the suffix of an arm's messages."""
    if side not in ARM_SIDES:
        raise ValueError(f"arm side must be one of {ARM_SIDES}, got {side!r}")
    return side.upper()


def command_signals(twist: np.ndarray, force_n: float, mode: Mode) -> dict[str, float]:
    """The signals of a ``CMD_*`` frame: one twist sample, the desired force and the mode."""
    return {
        "Vx": float(twist[0]),
        "Vy": float(twist[1]),
        "Wz": float(twist[2]),
        "ForceZ": float(force_n) if mode == Mode.PRESS else 0.0,
        "Mode": int(mode),
    }


def state_signals(state: ArmState, command_echo: int, mode: Mode) -> dict[str, dict[str, float]]:
    """The signals of an arm's four state frames, by part (see :data:`STATE_PARTS`)."""
    x, y, z = state.position
    roll, pitch, yaw = state.orientation
    fx, fy, fz = state.force
    tx, ty, tz = state.torque
    return {
        "POS": {"X": x, "Y": y, "Z": z, "CmdEcho": command_echo % COUNTER_MODULO},
        "ROT": {"Roll": roll, "Pitch": pitch, "Yaw": yaw, "ModeApplied": int(mode)},
        "FORCE": {"Fx": fx, "Fy": fy, "Fz": fz},
        "TORQUE": {"Tx": tx, "Ty": ty, "Tz": tz},
    }


class ArmStateAssembler:
    """Joins the latest ``POS``, ``ROT``, ``FORCE`` and ``TORQUE`` frames of one arm.

    Each part is kept with the time it arrived; the state's timestamp is the oldest part's, so a
    state is never younger than any value in it.
    """

    def __init__(self) -> None:
        self._parts: dict[str, tuple[Mapping[str, float], float]] = {}

    def offer(self, part: str, signals: Mapping[str, float], received_s: float) -> None:
        """Keep ``signals`` of ``part`` received at ``received_s``.

        Raises:
            ValueError: ``part`` is not one of :data:`STATE_PARTS`.
        """
        if part not in STATE_PARTS:
            raise ValueError(f"part must be one of {STATE_PARTS}, got {part!r}")
        self._parts[part] = (signals, received_s)

    def oldest_part_s(self) -> float | None:
        """When the oldest part arrived, or None until every part has."""
        if len(self._parts) < len(STATE_PARTS):
            return None
        return min(received for _, received in self._parts.values())

    def state(self) -> ArmState | None:
        """The arm's state from the latest parts, or None until every part has arrived."""
        oldest = self.oldest_part_s()
        if oldest is None:
            return None
        pos, rot = self._parts["POS"][0], self._parts["ROT"][0]
        force, torque = self._parts["FORCE"][0], self._parts["TORQUE"][0]
        return ArmState(
            position=(pos["X"], pos["Y"], pos["Z"]),
            orientation=(rot["Roll"], rot["Pitch"], rot["Yaw"]),
            force=(force["Fx"], force["Fy"], force["Fz"]),
            torque=(torque["Tx"], torque["Ty"], torque["Tz"]),
            timestamp=oldest,
        )
