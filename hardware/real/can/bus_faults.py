"""Seeded faults of the cell's CAN bus, injected on the host's side of it.

The faults are a list of typed entries (a draccus choice, ``type`` names its kind), each active
for a window of the cell's time (:class:`~hardware.faults.FaultWindow`: ``start_s``,
``duration_s``; null lasts to the end)::

    - {type: frame_loss, start_s: 1.0, duration_s: 0.5, rate: 0.2}
    - {type: heartbeat_stop, start_s: 3.0, direction: to_controller}
    - {type: bus_off, start_s: 6.0, duration_s: 0.1}

Frames travel ``to_controller`` (those the host sends: commands, heartbeat, e-stop) or
``to_host`` (those it receives: the arms' states, the controller's status and e-stop). Frame
faults act on one direction or ``both``; :class:`FaultyBus` applies them to the host's bus
object, in :meth:`~FaultyBus.send` for frames to the controller and in :meth:`~FaultyBus.recv` for
frames to the host. ``controller_fault`` and ``controller_estop`` are faults of the controller
itself: the controller emulator acts on them and :class:`FaultyBus` ignores them.

A frame meets the active faults in the order they are listed; the first that drops or holds it
ends its way. Every random decision comes from one generator per direction seeded from the
wrapper's seed, so the same seed and the same frames make the same decisions.
"""

from __future__ import annotations

import copy
import heapq
import itertools
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import draccus
import numpy as np

from hardware.faults import FaultWindow
from hardware.real.can.protocol import FaultCode, shipped_protocol

if TYPE_CHECKING:
    import can

TO_CONTROLLER = "to_controller"
TO_HOST = "to_host"
DIRECTIONS = (TO_CONTROLLER, TO_HOST)
"""The two directions of the bus, as the host sees it."""

_TIME_EPSILON_S = 1e-9  # a held frame due at a tick's time is due at that tick despite rounding


@dataclass(frozen=True)
class BusFaultConfig(FaultWindow, draccus.ChoiceRegistry):
    """Base of the CAN bus's faults; ``type`` names the registered kind."""


def _check_direction(direction: str, allowed: tuple[str, ...]) -> None:
    if direction not in allowed:
        raise ValueError(f"direction must be one of {', '.join(allowed)}, got {direction!r}")


@dataclass(frozen=True)
class FrameFaultConfig(BusFaultConfig):
    """A fault of a random share of the frames in one direction or both.

    Attributes:
        rate: the probability that a frame is affected, in (0, 1].
        direction: ``to_controller``, ``to_host`` or ``both``.
    """

    rate: float = 1.0
    direction: str = "both"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.rate <= 1:
            raise ValueError(f"rate must be in (0, 1], got {self.rate}")
        _check_direction(self.direction, ("both", *DIRECTIONS))

    def applies_to(self, direction: str) -> bool:
        """Whether the fault acts on frames travelling ``direction``."""
        return self.direction in ("both", direction)


@BusFaultConfig.register_subclass("frame_loss")
@dataclass(frozen=True)
class FrameLoss(FrameFaultConfig):
    """Frames lost: each is dropped with probability ``rate``.

    On a real bus: a receiver that misses frames (overrun of its buffer, a loose connector); the
    receiver sees gaps in the alive counters and, when enough are lost, its timeouts expire.
    """


@BusFaultConfig.register_subclass("frame_corruption")
@dataclass(frozen=True)
class FrameCorruption(FrameFaultConfig):
    """Corrupt frames: each, with probability ``rate``, arrives with one random data bit flipped.

    On a real bus CAN's own CRC catches bit errors on the wire; a corrupt frame that gets through
    comes from beyond it (a gateway, a driver's memory) and is what the protocol's end-to-end
    checksum is for: the receiver's decode refuses it.
    """


@BusFaultConfig.register_subclass("frame_delay")
@dataclass(frozen=True)
class FrameDelay(FrameFaultConfig):
    """Late frames: each, with probability ``rate``, is delivered ``delay_s`` late.

    On a real bus: latency in an adapter or driver queue, which keeps its order: a frame that is
    not delayed itself (``rate`` < 1, or just after the window) waits behind the late ones of its
    direction, so frames come late but never out of order.

    Attributes:
        delay_s: how late, s.
    """

    delay_s: float = 0.02

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.delay_s) and self.delay_s > 0):
            raise ValueError(f"delay_s must be finite and > 0, got {self.delay_s}")


@BusFaultConfig.register_subclass("frame_reorder")
@dataclass(frozen=True)
class FrameReorder(FrameFaultConfig):
    """Swapped frames: each, with probability ``rate``, goes right after the next of its message.

    The chosen frame is held back until the next frame with its identifier goes through (frames
    of other messages pass meanwhile), and is delivered right after it: the two arrive swapped,
    and the receiver's alive counter sees the second of the pair as old. One frame is held back
    at a time.

    On a real bus: a gateway or a driver that reorders its buffers.
    """


@BusFaultConfig.register_subclass("heartbeat_stop")
@dataclass(frozen=True)
class HeartbeatStop(BusFaultConfig):
    """One side's heartbeat stops: its heartbeat frames are dropped; every other frame flows.

    The heartbeat is ``HOST_HEARTBEAT`` to the controller, ``CTRL_STATUS`` to the host.

    On a real bus: the sending side's heartbeat task has hung while the rest of it runs; the
    receiver's heartbeat timeout expires.

    Attributes:
        direction: ``to_controller`` (the host's heartbeat) or ``to_host`` (the controller's).
    """

    direction: str = TO_CONTROLLER

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_direction(self.direction, DIRECTIONS)

    def applies_to(self, direction: str) -> bool:
        """Whether the fault acts on frames travelling ``direction``."""
        return self.direction == direction

    @property
    def frame_id(self) -> int:
        """The identifier of the heartbeat frames that are dropped."""
        name = "HOST_HEARTBEAT" if self.direction == TO_CONTROLLER else "CTRL_STATUS"
        return shipped_protocol().frame_id(name)


@BusFaultConfig.register_subclass("bus_off")
@dataclass(frozen=True)
class BusOff(BusFaultConfig):
    """The host's CAN controller is bus-off (after too many transmit errors).

    On a real bus: its state reads ``ERROR``, a send raises ``CanOperationError`` and nothing is
    received; frames held by other faults are lost with the controller's buffers.
    """


@BusFaultConfig.register_subclass("error_passive")
@dataclass(frozen=True)
class ErrorPassive(BusFaultConfig):
    """The host's CAN controller is error-passive (many bus errors, not yet bus-off).

    On a real bus: its state reads ``PASSIVE`` while frames still flow; a warning, not a failure.
    """


@BusFaultConfig.register_subclass("controller_fault")
@dataclass(frozen=True)
class ControllerFault(BusFaultConfig):
    """The controller faults: its status reports ``FAULT`` with ``code``.

    Acted on by the controller emulator, not by :class:`FaultyBus` (which ignores it): on a real
    bus the frames are healthy, it is their content that tells of the fault.

    Attributes:
        code: the fault code in ``CTRL_STATUS.FaultCode``, 1 to 255 (default ``DRIVE_FAULT``).
    """

    code: int = int(FaultCode.DRIVE_FAULT)

    def __post_init__(self) -> None:
        super().__post_init__()
        if (
            isinstance(self.code, bool)
            or not isinstance(self.code, int)
            or not 1 <= self.code <= 255
        ):
            raise ValueError(f"code must be an integer in 1..255, got {self.code!r}")


@BusFaultConfig.register_subclass("controller_estop")
@dataclass(frozen=True)
class ControllerEstop(BusFaultConfig):
    """The controller's e-stop is pressed: it sends ``CTRL_ESTOP`` and holds.

    Acted on by the controller emulator, not by :class:`FaultyBus` (which ignores it).
    """


def _flip_one_bit(message: can.Message, rng: np.random.Generator) -> can.Message:
    bit = int(rng.integers(len(message.data) * 8))
    flipped = copy.copy(message)
    flipped.data = bytearray(message.data)  # the copy shares the original's buffer
    flipped.data[bit // 8] ^= 1 << (bit % 8)
    return flipped


def _restamped(message: can.Message, timestamp: float) -> can.Message:
    late = copy.copy(message)
    late.timestamp = timestamp
    return late


class FaultyBus:
    """The host's side of a CAN bus behind the bus faults of a list.

    Has the part of a python-can bus the host's bridge uses (``send``, ``recv``, ``state``,
    ``shutdown``). Frames no fault affects pass through as they are; without bus faults in the
    list every call goes straight to the bus.

    Frames held by a delay are sent by a later :meth:`send` or :meth:`recv` once due, and are
    returned by a later :meth:`recv` once due; a frame held back by a reorder goes right after the
    next frame of its direction. A held frame to the host carries the time it is delivered late
    by (a delayed one its timestamp plus the delay, a swapped one that of the frame it follows).

    One thread may :meth:`recv` while another sends: the wrapper's state is guarded by a lock,
    which is never held while waiting in the bus's ``recv``.

    Args:
        bus: the host's python-can bus.
        faults: all of the cell's bus faults (``controller_fault`` and ``controller_estop`` are
            ignored).
        clock: the cell's time, s since the episode's start; it is expected to run at the pace
            of the wall clock, as ``recv``'s timeout is measured on the latter.
        seed: seed of the random decisions.
    """

    def __init__(
        self,
        bus: can.BusABC,
        faults: Sequence[BusFaultConfig],
        clock: Callable[[], float],
        seed: int,
    ) -> None:
        self.bus = bus
        self.clock = clock
        self._frame_faults = tuple(
            f for f in faults if isinstance(f, FrameFaultConfig | HeartbeatStop)
        )
        self._bus_off = tuple(f for f in faults if isinstance(f, BusOff))
        self._passive = tuple(f for f in faults if isinstance(f, ErrorPassive))
        self._faulty = bool(self._frame_faults or self._bus_off or self._passive)
        self._kinds = {f: BusFaultConfig.get_choice_name(type(f)) for f in faults}
        children = np.random.SeedSequence(int(seed)).spawn(len(DIRECTIONS))
        self._rngs = {
            d: np.random.default_rng(s) for d, s in zip(DIRECTIONS, children, strict=True)
        }
        self._lock = threading.Lock()
        self._held: dict[str, list[tuple[float, int, can.Message]]] = {d: [] for d in DIRECTIONS}
        self._swapped: dict[str, can.Message | None] = dict.fromkeys(DIRECTIONS)
        self._late_until = dict.fromkeys(DIRECTIONS, -math.inf)  # the last delayed frame's due
        self._sequence = itertools.count()  # orders held frames due at the same time
        self._counts: Counter[tuple[str, str]] = Counter()

    @property
    def counts(self) -> dict[tuple[str, str], int]:
        """How many frames each kind of fault affected, by ``(kind, direction)``.

        For example ``counts[("frame_loss", "to_host")]``: frames dropped, corrupted, delayed or
        held back; for ``bus_off``: sends refused and frames discarded. A snapshot (a copy).
        """
        with self._lock:
            return dict(self._counts)

    @property
    def state(self) -> can.BusState:
        """``ERROR`` while bus-off, ``PASSIVE`` while error-passive, else the bus's own state."""
        import can

        now = self.clock()
        if any(f.active(now) for f in self._bus_off):
            return can.BusState.ERROR
        if any(f.active(now) for f in self._passive):
            return can.BusState.PASSIVE
        return self.bus.state

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` to the controller through the faults, and the held frames now due.

        Raises:
            can.CanOperationError: the bus is off, or the bus's own ``send`` failed.
        """
        if not self._faulty:
            self.bus.send(msg, timeout)
            return
        with self._lock:
            now = self.clock()
            if self._off(now):
                import can

                self._counts["bus_off", TO_CONTROLLER] += 1
                raise can.CanOperationError("bus-off")
            for message in self._due(TO_CONTROLLER, now) + self._through(TO_CONTROLLER, msg, now):
                self.bus.send(message, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame from the controller the faults let through, or None after ``timeout``.

        A held frame that is due comes first; else the bus is waited on up to when the next held
        frame is due, or the timeout, whichever is first. Frames the faults drop or hold do not
        end the wait: None means the bus itself had nothing more before the timeout. Held frames
        to the controller that are due are sent too, so this may raise what the bus's ``send``
        raises.

        Args:
            timeout: how long to wait at most, s of wall-clock time; None: until a frame comes.
        """
        if not self._faulty:
            return self.bus.recv(timeout)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            with self._lock:
                now = self.clock()
                off = self._off(now)
                if not off:
                    for message in self._due(TO_CONTROLLER, now):
                        self.bus.send(message)
                    held = self._due(TO_HOST, now, limit=1)
                    if held:
                        return held[0]
                wake_s = self._wake_s(now, off)
            waits = [wake_s - now] if wake_s is not None else []
            if deadline is not None:
                waits.append(deadline - time.monotonic())
            message = self.bus.recv(max(min(waits), 0.0) if waits else None)
            if message is None:
                if deadline is not None and time.monotonic() >= deadline:
                    return None
                continue
            with self._lock:
                delivered = self._arrived(message)
            if delivered is not None:
                return delivered

    def shutdown(self) -> None:
        """Shut the bus down; held frames are lost."""
        with self._lock:
            for direction in DIRECTIONS:
                self._held[direction].clear()
                self._swapped[direction] = None
                self._late_until[direction] = -math.inf
        self.bus.shutdown()

    def _off(self, now: float) -> bool:
        """Whether the bus is off at ``now``; held frames are discarded if so."""
        if not any(f.active(now) for f in self._bus_off):
            return False
        for direction in DIRECTIONS:
            lost = len(self._held[direction]) + (self._swapped[direction] is not None)
            if lost:
                self._counts["bus_off", direction] += lost
            self._held[direction].clear()
            self._swapped[direction] = None
            self._late_until[direction] = -math.inf
        return True

    def _wake_s(self, now: float, off: bool) -> float | None:
        """When ``recv`` must look again without a frame: the bus-off's end or the next due."""
        if off:
            end_s = min(f.end_s for f in self._bus_off if f.active(now))
            return None if math.isinf(end_s) else end_s
        held = self._held[TO_HOST]
        return held[0][0] if held else None

    def _due(self, direction: str, now: float, limit: float = math.inf) -> list[can.Message]:
        """Up to ``limit`` held frames of ``direction`` due at ``now``, taken out in order."""
        held = self._held[direction]
        due = []
        while held and held[0][0] <= now + _TIME_EPSILON_S and len(due) < limit:
            due.append(heapq.heappop(held)[2])
        return due

    def _arrived(self, message: can.Message) -> can.Message | None:
        """A frame from the bus, through the faults: the one to return now, if any."""
        now = self.clock()
        if self._off(now):
            self._counts["bus_off", TO_HOST] += 1
            return None
        passed = self._through(TO_HOST, message, now)
        if len(passed) == 2:  # the swapped frame is returned by the next recv
            heapq.heappush(
                self._held[TO_HOST],
                (now, next(self._sequence), _restamped(passed[1], passed[0].timestamp)),
            )
        return passed[0] if passed else None

    def _through(self, direction: str, message: can.Message, now: float) -> list[can.Message]:
        """The frames to deliver at once, in order, when ``message`` meets the faults at ``now``."""
        message = self._affected(direction, message, now)
        if message is None:
            return []
        # A queue keeps its order: behind frames still held, due or not (a receiver woken late
        # finds both the due ones and this frame).
        if self._held[direction] or self._late_until[direction] > now + _TIME_EPSILON_S:
            due = max(self._late_until[direction], now)
            late = _restamped(message, message.timestamp + due - now)
            heapq.heappush(self._held[direction], (due, next(self._sequence), late))
            return []
        swapped = self._swapped[direction]
        if swapped is None or swapped.arbitration_id != message.arbitration_id:
            return [message]
        self._swapped[direction] = None
        return [message, swapped]

    def _affected(self, direction: str, message: can.Message, now: float) -> can.Message | None:
        """``message`` as the faults active at ``now`` let it through at once; None if not.

        None: the frame was dropped, or is held (delayed or held back).
        """
        rng = self._rngs[direction]
        for fault in self._frame_faults:
            if not (fault.active(now) and fault.applies_to(direction)):
                continue
            if not self._hits(fault, direction, message, rng):
                continue
            self._counts[self._kinds[fault], direction] += 1
            if isinstance(fault, FrameCorruption):
                message = _flip_one_bit(message, rng)
                continue
            if isinstance(fault, FrameDelay):
                late = _restamped(message, message.timestamp + fault.delay_s)
                due = max(now + fault.delay_s, self._late_until[direction])
                self._late_until[direction] = due
                heapq.heappush(self._held[direction], (due, next(self._sequence), late))
            elif isinstance(fault, FrameReorder):
                self._swapped[direction] = message
            return None  # dropped or held
        return message

    def _hits(
        self, fault: BusFaultConfig, direction: str, message: can.Message, rng: np.random.Generator
    ) -> bool:
        """Whether ``fault``, active for ``direction``, affects ``message``."""
        if isinstance(fault, HeartbeatStop):
            return message.arbitration_id == fault.frame_id
        if isinstance(fault, FrameReorder) and self._swapped[direction] is not None:
            return False  # one frame is held back at a time
        if isinstance(fault, FrameCorruption) and not message.data:
            return False  # no bit to flip
        return rng.random() < fault.rate
