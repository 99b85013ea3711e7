"""The host's side of the CAN link: both arms as a :class:`~hardware.interfaces.DualArm`.

:class:`CanDualArm` speaks the protocol of ``rtff_cell.dbc`` (:mod:`hardware.real.can.protocol`)
over a python-can bus. The tree ticks at 20 Hz; the arm controller must not see 20 Hz steps, so
:meth:`CanDualArm.send` only hands the period's jerk-limited twist profile to a **sender thread**
that streams it sample by sample at the command rate (the DBC's ``CMD_*`` cycle time, 2 ms) and
then holds the last sample; it also sends the host's heartbeat. A **receiver thread** keeps each
arm's latest state with the time its frames arrived, on the cell's clock, and watches the link.

Watchdogs, each a fault that latches (the first one wins) and that the tree's Safety branch sees
through :meth:`CanDualArm.fault` (never an exception out of a tick):

* an arm's state older than ``state_timeout_s`` (any of its four state messages missing);
* the controller's status (its heartbeat) older than ``heartbeat_timeout_s``;
* ``frame_error_limit`` bad frames (wrong checksum or length, a repeated or older alive counter,
  CAN error frames) within ``frame_error_window_s``; a single bad frame is only discarded;
* the host's CAN controller error-passive or bus-off, or a send that fails;
* a fault code or the FAULT state in the controller's status;
* an e-stop from the controller (``CTRL_ESTOP``).

Once a fault is latched the sender streams only the safe command (``LIFT``, zero twist) and the
heartbeat says ``SAFE``; whatever the tree sends afterwards is dropped. :meth:`disconnect`
(also run at interpreter exit) streams ``LIFT`` for ``shutdown_lift_s``, sends one ``SHUTDOWN``
heartbeat, stops both threads and closes the bus. python-can is imported only when
:meth:`connect` opens a bus itself.

The stream, the heartbeat and the watchdogs begin with the first :meth:`send`, not at
:meth:`connect`: what runs in between (the first frame, the estimator's warm-up, compiling) may
hold the interpreter for a while, and the controller stays ``READY`` with its pads hovering until
it is commanded.
"""

from __future__ import annotations

import atexit
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hardware.interfaces import (
    ARM_SIDES,
    ArmCommand,
    ConnectionContext,
    DualArmCommand,
    DualArmState,
)
from hardware.real.can.bus_load import frame_bits
from hardware.real.can.protocol import (
    COUNTER_MODULO,
    STATE_PARTS,
    AliveCounter,
    ArmStateAssembler,
    CellProtocol,
    ControllerState,
    FrameError,
    HostState,
    Mode,
    command_signals,
    fault_name,
    shipped_protocol,
    side_suffix,
)

_RECEIVE_POLL_S = 0.005  # the receiver checks its watchdogs at least this often
_HEARTBEAT_MESSAGE = "HOST_HEARTBEAT"


class Bus(Protocol):
    """What the bridge needs of a python-can bus (``can.BusABC`` is one)."""

    def send(self, msg: Any, timeout: float | None = None) -> None:
        """Send one frame; raises ``can.CanError`` when it cannot."""

    def recv(self, timeout: float | None = None) -> Any:
        """The next frame, or None after ``timeout`` seconds."""

    @property
    def state(self) -> Any:
        """The CAN controller's ``can.BusState``."""

    def shutdown(self) -> None:
        """Close the bus."""


class ArmLinkError(RuntimeError):
    """The link cannot deliver what was asked (no state yet, not connected)."""


@dataclass(frozen=True)
class CanLinkConfig:
    """The CAN link to the arm controller.

    Attributes:
        interface: python-can interface (``socketcan``, ``pcan``, ``kvaser``, ``slcan``,
            ``vector``, ``virtual``, ...).
        channel: the interface's channel (``can0``, ``PCAN_USBBUS1``, ``/dev/ttyACM0``, ...).
        bitrate: nominal bitrate, bit/s (the protocol is budgeted for 1 Mbit/s).
        state_timeout_s: longest an arm's state may go without a fresh frame, s.
        heartbeat_timeout_s: longest the controller's status may go unheard, s.
        connect_timeout_s: how long :meth:`CanDualArm.connect` waits for the first full state.
        frame_error_limit: bad frames within ``frame_error_window_s`` that make a fault.
        frame_error_window_s: the window of ``frame_error_limit``, s.
        shutdown_lift_s: how long the safe command streams before the link closes, s.
    """

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 1_000_000
    state_timeout_s: float = 0.1
    heartbeat_timeout_s: float = 0.2
    connect_timeout_s: float = 2.0
    frame_error_limit: int = 3
    frame_error_window_s: float = 0.5
    shutdown_lift_s: float = 0.3

    def __post_init__(self) -> None:
        if not self.interface or not self.channel:
            raise ValueError("interface and channel must be non-empty")
        if self.bitrate <= 0:
            raise ValueError(f"bitrate must be > 0, got {self.bitrate}")
        for name in (
            "state_timeout_s",
            "heartbeat_timeout_s",
            "connect_timeout_s",
            "frame_error_window_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not (math.isfinite(self.shutdown_lift_s) and self.shutdown_lift_s >= 0):
            raise ValueError(f"shutdown_lift_s must be finite and >= 0, got {self.shutdown_lift_s}")
        if self.frame_error_limit < 1:
            raise ValueError(f"frame_error_limit must be >= 1, got {self.frame_error_limit}")

    def open_bus(self) -> Bus:
        """A python-can bus on this interface and channel.

        Raises:
            ConnectionError: python-can cannot open it (names interface, channel and cause).
        """
        import can

        try:
            return can.Bus(interface=self.interface, channel=self.channel, bitrate=self.bitrate)
        except (can.CanError, ImportError, OSError, ValueError) as error:
            raise ConnectionError(
                f"cannot open CAN interface {self.interface!r} channel {self.channel!r} at "
                f"{self.bitrate} bit/s: {error}"
            ) from error


@dataclass(frozen=True)
class LinkReport:
    """How the link did, from :meth:`connect` on.

    Attributes:
        elapsed_s: time the link was up, s.
        frames_sent: frames the host sent.
        frames_received: frames received with a valid checksum.
        frames_lost: frames missing by the alive counters of the received messages.
        bad_frames: frames discarded (checksum, length, counter, error frames).
        round_trip_ms: (p50, p99) from sending a command sample to the first state frame that
            echoes it, ms; None without samples.
        round_trips: round trips measured.
        sender_periods: command periods the sender streamed.
        sender_overruns: periods the sender started later than one period after its deadline.
        sender_jitter_ms: (p50, p99, max) of |actual - nominal| send period, ms.
        bus_load: measured share of the bitrate used by the frames sent and received (nominal
            frame lengths).
        fault: the latched fault, '' if none.
        fault_at_s: when it latched, on the cell's clock, s.
    """

    elapsed_s: float
    frames_sent: int
    frames_received: int
    frames_lost: int
    bad_frames: int
    round_trip_ms: tuple[float, float] | None
    round_trips: int
    sender_periods: int
    sender_overruns: int
    sender_jitter_ms: tuple[float, float, float] | None
    bus_load: float
    fault: str
    fault_at_s: float | None


class _Stream:
    """One arm's command samples for the sender: the twists, the force and the mode."""

    def __init__(self, twists: np.ndarray, force_n: float, mode: Mode) -> None:
        self.twists = twists
        self.force_n = force_n
        self.mode = mode
        self.index = 0

    @classmethod
    def of(cls, command: ArmCommand) -> _Stream:
        twists = command.profile if command.profile is not None and len(command.profile) else None
        if twists is None:
            twists = np.array([[command.vx, command.vy, command.wz]])
        return cls(twists, command.fz, Mode.PRESS if command.presses else Mode.HOVER)

    def next_sample(self) -> np.ndarray:
        sample = self.twists[min(self.index, len(self.twists) - 1)]
        self.index += 1
        return sample


_SAFE = _Stream(np.zeros((1, 3)), 0.0, Mode.LIFT)


class CanDualArm(ConnectionContext):
    """Both arms over CAN; implements :class:`~hardware.interfaces.DualArm` (see the module).

    Args:
        link: the link's configuration.
        clock: the cell's clock, s (state timestamps, watchdogs and faults use it).
        bus_factory: opens the bus (default: :meth:`CanLinkConfig.open_bus`).
        protocol: the protocol (default: the shipped DBC).
    """

    def __init__(
        self,
        link: CanLinkConfig,
        clock: Callable[[], float] = time.monotonic,
        bus_factory: Callable[[], Bus] | None = None,
        protocol: CellProtocol | None = None,
    ) -> None:
        self.link = link
        self.clock = clock
        self.protocol = protocol or shipped_protocol()
        self._bus_factory = bus_factory or link.open_bus
        self.command_period_s = self.protocol.cycle_s("CMD_LEFT")
        heartbeat_s = self.protocol.cycle_s(_HEARTBEAT_MESSAGE)
        self._heartbeat_every = max(1, round(heartbeat_s / self.command_period_s))
        self._lock = threading.Lock()
        self._bus: Bus | None = None
        self._threads: list[threading.Thread] = []
        self._running = False
        self._reset_link_state()

    # ------------------------------------------------------------------ DualArm
    def connect(self) -> None:
        """Open the bus and wait for both arms' first state and the controller's; idempotent.

        Raises:
            ConnectionError: the bus cannot be opened, or no full state and status arrive within
                ``connect_timeout_s`` (the message says what did arrive).
        """
        if self._bus is not None:
            return
        self._reset_link_state()
        self._bus = self._bus_factory()
        self._running = True
        self._started_s = self.clock()
        self._threads = [
            threading.Thread(target=self._receive, name="rtff-can-receiver", daemon=True),
            threading.Thread(target=self._stream, name="rtff-can-sender", daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        atexit.register(self.disconnect)
        deadline = time.monotonic() + self.link.connect_timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                ready = self._status_at is not None and all(
                    a.state() is not None for a in self._assemblers.values()
                )
            if ready:
                return
            time.sleep(0.005)
        heard = self._heard_summary()
        self.disconnect()
        raise ConnectionError(
            f"no full state from the arm controller on {self.link.interface}:{self.link.channel} "
            f"within {self.link.connect_timeout_s} s (heard: {heard}); is it powered, on the bus "
            "and at the same bitrate?"
        )

    def is_connected(self) -> bool:  # noqa: D102
        return self._bus is not None

    def read(self) -> DualArmState:
        """Both arms' latest state, stamped with when their oldest part arrived (cell clock).

        Raises:
            ArmLinkError: not connected, or an arm has not reported a full state yet.
        """
        with self._lock:
            if self._bus is None:
                raise ArmLinkError("cannot read: the CAN arms are not connected")
            states = [self._assemblers[side].state() for side in ARM_SIDES]
        if any(state is None for state in states):
            raise ArmLinkError("no full arm state received yet")
        return DualArmState(*states)

    def send(self, command: DualArmCommand) -> None:
        """Stream the command's profiles from the next command period on (dropped after a fault).

        Raises:
            ArmLinkError: not connected.
        """
        with self._lock:
            if self._bus is None:
                raise ArmLinkError("cannot send: the CAN arms are not connected")
            if self._fault:
                return
            self._streams = {"left": _Stream.of(command.left), "right": _Stream.of(command.right)}
            self._armed = True

    def disconnect(self) -> None:
        """Lift the pads, stop the heartbeat and close the bus; idempotent."""
        if self._bus is None:
            return
        with self._lock:
            self._streams = dict.fromkeys(ARM_SIDES, _SAFE)
            self._closing = True
        if self._running and self._armed and self.link.shutdown_lift_s > 0:
            time.sleep(self.link.shutdown_lift_s)
        self._running = False
        for thread in self._threads:
            thread.join(timeout=1.0)
        self._send_frame(_HEARTBEAT_MESSAGE, {"HostState": int(HostState.SHUTDOWN)})
        try:
            self._bus.shutdown()
        finally:
            self._bus = None
            atexit.unregister(self.disconnect)

    # ------------------------------------------------------------------ health
    def fault(self) -> str:
        """The latched fault, '' while the link is healthy."""
        if self._bus is not None:
            self._check_watchdogs(self.clock())
        return self._fault

    def report_json(self) -> dict[str, Any]:
        """:meth:`report` as plain values, with the interface and the bitrate."""
        return {
            **vars(self.report()),
            "interface": self.link.interface,
            "channel": self.link.channel,
            "bitrate": self.link.bitrate,
        }

    def report(self) -> LinkReport:
        """The link's statistics so far."""
        with self._lock:
            now = self.clock()
            elapsed = max(now - self._started_s, 1e-9) if self._started_s is not None else 0.0
            trips = np.asarray(self._round_trips) * 1e3
            periods = np.diff(np.asarray(self._send_times))
            jitter = np.abs(periods - self.command_period_s) * 1e3
            return LinkReport(
                elapsed_s=elapsed,
                frames_sent=self._frames_sent,
                frames_received=self._frames_received,
                frames_lost=sum(c.lost for c in self._counters.values()),
                bad_frames=self._bad_total,
                round_trip_ms=_median_p99(trips),
                round_trips=len(trips),
                sender_periods=len(self._send_times),
                sender_overruns=self._sender_overruns,
                sender_jitter_ms=(
                    (
                        float(np.median(jitter)),
                        float(np.percentile(jitter, 99)),
                        float(jitter.max()),
                    )
                    if len(jitter)
                    else None
                ),
                bus_load=self._bits / elapsed / self.link.bitrate if elapsed > 0 else 0.0,
                fault=self._fault,
                fault_at_s=self._fault_at,
            )

    # ------------------------------------------------------------------ threads
    def _reset_link_state(self) -> None:
        self._assemblers = {side: ArmStateAssembler() for side in ARM_SIDES}
        self._counters: dict[str, AliveCounter] = {}
        self._sent_counters = dict.fromkeys(self.protocol.names(), 0)
        self._streams = {side: _Stream.of(ArmCommand()) for side in ARM_SIDES}
        self._sent_at = {side: [None] * COUNTER_MODULO for side in ARM_SIDES}
        self._last_echo: dict[str, int | None] = dict.fromkeys(ARM_SIDES)
        self._round_trips: deque[float] = deque(maxlen=100_000)
        self._send_times: deque[float] = deque(maxlen=100_000)
        self._bad_frames: deque[float] = deque()
        self._bad_total = 0
        self._last_bad = ""
        self._status_at: float | None = None
        self._frames_sent = 0
        self._frames_received = 0
        self._sender_overruns = 0
        self._bits = 0
        self._fault = ""
        self._fault_at: float | None = None
        self._started_s: float | None = None
        self._closing = False
        self._armed = False

    def _stream(self) -> None:
        period = self.command_period_s
        deadline = time.monotonic()
        tick = 0
        while self._running:
            now = time.monotonic()
            if not self._armed:  # nothing is streamed before the first command
                time.sleep(period)
                deadline = time.monotonic()
                continue
            if now < deadline:
                time.sleep(deadline - now)
            elif now - deadline > period:
                with self._lock:
                    self._sender_overruns += 1
                deadline = now
            with self._lock:
                self._send_times.append(time.monotonic())
                streams = dict.fromkeys(ARM_SIDES, _SAFE) if self._fault else self._streams
                samples = {side: (s, s.next_sample()) for side, s in streams.items()}
            for side, (stream, twist) in samples.items():
                name = f"CMD_{side_suffix(side)}"
                counter = self._send_frame(
                    name, command_signals(twist, stream.force_n, stream.mode)
                )
                with self._lock:
                    self._sent_at[side][counter] = self.clock()
            if tick % self._heartbeat_every == 0:
                state = HostState.SAFE if self._fault or self._closing else HostState.RUNNING
                self._send_frame(_HEARTBEAT_MESSAGE, {"HostState": int(state)})
            tick += 1
            deadline += period

    def _send_frame(self, name: str, signals: dict[str, float]) -> int:
        """Send one frame of ``name``; its alive counter (a failed send is a fault)."""
        import can

        with self._lock:
            counter = self._sent_counters[name]
            self._sent_counters[name] = (counter + 1) % COUNTER_MODULO
        frame_id, data = self.protocol.encode(name, signals, counter)
        message = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
        try:
            self._bus.send(message, timeout=self.command_period_s)
        except can.CanError as error:
            self._latch(f"CAN send failed ({error}); bus-off?", self.clock())
        else:
            with self._lock:
                self._frames_sent += 1
                self._bits += frame_bits(len(data), worst_case=False)
        return counter

    def _receive(self) -> None:
        import can

        while self._running:
            try:
                message = self._bus.recv(timeout=_RECEIVE_POLL_S)
            except can.CanError as error:
                self._latch(f"CAN receive failed ({error})", self.clock())
                time.sleep(_RECEIVE_POLL_S)
                continue
            now = self.clock()
            if message is not None:
                self._handle(message, now)
            self._check_watchdogs(now)

    def _handle(self, message: Any, now: float) -> None:
        if message.is_error_frame:
            self._bad_frame("a CAN error frame", now)
            return
        try:
            frame = self.protocol.decode(message.arbitration_id, bytes(message.data))
        except FrameError as error:
            self._bad_frame(str(error), now)
            return
        counter = self._counters.get(frame.name)
        if counter is None:
            counter = self._counters[frame.name] = AliveCounter(self.protocol.cycle_s(frame.name))
        if not counter.accept(frame.counter, now):
            self._bad_frame(f"{frame.name}: alive counter {frame.counter} out of order", now)
            return
        with self._lock:
            self._frames_received += 1
            self._bits += frame_bits(len(message.data), worst_case=False)
        kind, _, suffix = frame.name.rpartition("_")
        if kind in STATE_PARTS and suffix.lower() in ARM_SIDES:
            self._on_state(suffix.lower(), kind, frame.signals, now)
        elif frame.name == "CTRL_STATUS":
            self._on_status(frame.signals, now)
        elif frame.name == "CTRL_ESTOP" and frame.signals["Active"]:
            self._latch(f"e-stop from the controller (reason {int(frame.signals['Reason'])})", now)

    def _on_state(self, side: str, part: str, signals: dict, now: float) -> None:
        with self._lock:
            self._assemblers[side].offer(part, signals, now)
            if part != "POS":
                return
            echo = int(signals["CmdEcho"])
            if echo != self._last_echo[side]:
                sent = self._sent_at[side][echo]
                if sent is not None and self._last_echo[side] is not None:
                    trip = now - sent
                    if 0.0 <= trip < COUNTER_MODULO * self.command_period_s:
                        self._round_trips.append(trip)
                self._last_echo[side] = echo

    def _on_status(self, signals: dict, now: float) -> None:
        with self._lock:
            self._status_at = now
        code = int(signals["FaultCode"])
        if code:
            self._latch(f"controller fault {fault_name(code)} ({code})", now)
        elif int(signals["CtrlState"]) == ControllerState.FAULT:
            self._latch("controller in FAULT state", now)

    def _bad_frame(self, why: str, now: float) -> None:
        with self._lock:
            self._bad_total += 1
            self._last_bad = why
            window = self._bad_frames
            window.append(now)
            while window and window[0] < now - self.link.frame_error_window_s:
                window.popleft()
            count = len(window)
        if count >= self.link.frame_error_limit:
            self._latch(
                f"{count} bad CAN frames within {self.link.frame_error_window_s} s (last: {why})",
                now,
            )

    def _check_watchdogs(self, now: float) -> None:
        import can

        if self._fault or not self._armed:
            return
        bus = self._bus  # disconnect() may let go of it meanwhile
        state = bus.state if bus is not None else None
        # stamped when seen: the state is read after ``now``, and may have changed in between
        if state == can.BusState.ERROR:
            self._latch("CAN controller bus-off", max(now, self.clock()))
        elif state == can.BusState.PASSIVE:
            self._latch("CAN controller error-passive", max(now, self.clock()))
        with self._lock:
            ages = {side: now - a.oldest_part_s() for side, a in self._assemblers.items()}
            status_age = now - self._status_at
        for side, age in ages.items():
            if age > self.link.state_timeout_s:
                self._latch(
                    f"no {side} arm state for {age * 1e3:.0f} ms "
                    f"(limit {self.link.state_timeout_s * 1e3:.0f} ms)",
                    now,
                )
                return
        if status_age > self.link.heartbeat_timeout_s:
            self._latch(
                f"controller heartbeat lost for {status_age * 1e3:.0f} ms "
                f"(limit {self.link.heartbeat_timeout_s * 1e3:.0f} ms)",
                now,
            )

    def _latch(self, reason: str, now: float) -> None:
        with self._lock:
            if self._fault or self._closing:
                return
            self._fault = f"CAN: {reason}"
            self._fault_at = now

    def _heard_summary(self) -> str:
        with self._lock:
            names = sorted(self._counters)
        return ", ".join(names) if names else "nothing"


def _median_p99(values: np.ndarray) -> tuple[float, float] | None:
    """``(median, 99th percentile)`` of ``values``, None when empty."""
    if not len(values):
        return None
    return float(np.median(values)), float(np.percentile(values, 99))
