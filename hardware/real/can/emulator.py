"""The arm controller, emulated: a simulated world behind the CAN messages, on the wall clock.

:class:`ControllerEmulator` is the reference implementation of what the low-level controller of
a real cell must do with ``rtff_cell.dbc`` (see the README's "Running on a real cell"). On its own
thread, every low-level tick (the physics' 2 ms) it

* takes the newest valid ``CMD_LEFT`` / ``CMD_RIGHT`` sample and hands it to its arm (the pads'
  impedance law runs inside the simulated physics at 500 Hz, as it would on the controller);
* steps the world by the ticks that are due on the wall clock (it catches up after a late tick,
  at most ``max_catch_up_ticks`` at once, and counts the late ticks as overruns);
* every state cycle (``POS_*`` cycle time, 4 ms) sends each arm's ``POS``, ``ROT``, ``FORCE``
  and ``TORQUE``, echoing the alive counter of the last command applied;
* every status cycle (20 ms) sends ``CTRL_STATUS`` (its heartbeat), and ``CTRL_ESTOP`` while an
  e-stop is active.

Its own watchdogs latch a fault, lift both pads and hold them (``HOLDING`` / ``FAULT``) until
:meth:`ControllerEmulator.reset`: no command for ``command_timeout_s`` once commands have begun,
no host heartbeat for ``heartbeat_timeout_s`` once one was heard, ``frame_error_limit`` bad
frames within ``frame_error_window_s``, a host e-stop. Injected controller faults (a fault code,
an e-stop of its own) act the same way. A ``SHUTDOWN`` heartbeat lifts the pads without a fault.
The world is stepped under :attr:`ControllerEmulator.lock`; anything else reading it (the camera,
ground truth) must hold that lock.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hardware.faults import FaultWindow
from hardware.interfaces import ARM_SIDES, ArmCommand, DualArmCommand
from hardware.real.can.bridge import Bus
from hardware.real.can.protocol import (
    COUNTER_MODULO,
    STATE_PARTS,
    AliveCounter,
    CellProtocol,
    ControllerState,
    FaultCode,
    FrameError,
    HostState,
    Mode,
    fault_name,
    shipped_protocol,
    side_suffix,
    state_signals,
)
from hardware.sim.world import SimWorld

_LOG_ROWS = 120_000  # two arms' commands over two minutes at 500 Hz
_ESTOP_BUTTON = 1  # CTRL_ESTOP.Reason: the controller's own e-stop button


@dataclass(frozen=True)
class EmulatorConfig:
    """The emulated controller's watchdogs and pacing.

    Attributes:
        command_timeout_s: longest an arm may go without a command once commands began, s.
        heartbeat_timeout_s: longest the host's heartbeat may go unheard once heard, s.
        frame_error_limit: bad frames within ``frame_error_window_s`` that make a fault.
        frame_error_window_s: the window of ``frame_error_limit``, s.
        max_catch_up_ticks: most physics ticks stepped at once after a late tick.
    """

    command_timeout_s: float = 0.1
    heartbeat_timeout_s: float = 0.2
    frame_error_limit: int = 3
    frame_error_window_s: float = 0.5
    max_catch_up_ticks: int = 25

    def __post_init__(self) -> None:
        for name in ("command_timeout_s", "heartbeat_timeout_s", "frame_error_window_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.frame_error_limit < 1:
            raise ValueError(f"frame_error_limit must be >= 1, got {self.frame_error_limit}")
        if self.max_catch_up_ticks < 1:
            raise ValueError(f"max_catch_up_ticks must be >= 1, got {self.max_catch_up_ticks}")


@dataclass(frozen=True)
class InjectedControllerFault:
    """A controller-side fault to emulate: a fault code, or an e-stop of the controller's own.

    Attributes:
        window: when it happens (on the cell's clock).
        code: the fault code reported (``FaultCode.ESTOP`` for an e-stop).
        estop: whether it is an e-stop (then ``CTRL_ESTOP`` is sent while it lasts).
    """

    window: FaultWindow
    code: int
    estop: bool = False


COMMAND_LOG = np.dtype(
    [("time_s", "f8"), ("side", "i1"), ("mode", "i1"), ("twist", "f8", 3), ("force_n", "f8")]
)
"""A row of :meth:`EmulatorStats.commands_received`: when, which arm (0 left, 1 right), what."""


@dataclass
class EmulatorStats:
    """What the emulator did.

    Attributes:
        ticks: physics ticks stepped.
        overruns: loop iterations that had to step more than one tick.
        commands: command frames received.
        bad_frames: frames discarded.
        fault: the latched fault code's name, '' if none.
        fault_at_s: when it latched, on the cell's clock.
    """

    ticks: int = 0
    overruns: int = 0
    commands: int = 0
    bad_frames: int = 0
    fault: str = ""
    fault_at_s: float | None = None
    _log: np.ndarray = field(default_factory=lambda: np.zeros(_LOG_ROWS, COMMAND_LOG), repr=False)

    def record(self, time_s: float, side: str, mode: Mode, twist, force_n: float) -> None:
        """Log one received command (the newest ``_LOG_ROWS`` are kept)."""
        self._log[self.commands % _LOG_ROWS] = (time_s, ARM_SIDES.index(side), mode, twist, force_n)
        self.commands += 1

    def commands_received(self) -> np.ndarray:
        """The logged command samples (:data:`COMMAND_LOG` rows), oldest first."""
        if self.commands <= _LOG_ROWS:
            return self._log[: self.commands].copy()
        start = self.commands % _LOG_ROWS
        return np.concatenate([self._log[start:], self._log[:start]])


class ControllerEmulator:
    """The emulated low-level controller (see the module).

    Args:
        world: the simulated world whose arms it drives (it alone steps it while running).
        bus: its side of the bus.
        clock: the cell's clock, s.
        config: watchdogs and pacing.
        injected: controller-side faults to emulate.
        protocol: the protocol (default: the shipped DBC).
    """

    def __init__(
        self,
        world: SimWorld,
        bus: Bus,
        clock: Callable[[], float],
        config: EmulatorConfig | None = None,
        injected: Sequence[InjectedControllerFault] = (),
        protocol: CellProtocol | None = None,
    ) -> None:
        self.world = world
        self.bus = bus
        self.clock = clock
        self.config = config or EmulatorConfig()
        self.injected = tuple(injected)
        self.protocol = protocol or shipped_protocol()
        self.lock = threading.Lock()
        self.tick_s = world.config.physics.tick_s
        self._state_every = self._ticks_of("POS_LEFT")
        self._status_every = self._ticks_of("CTRL_STATUS")
        self._thread: threading.Thread | None = None
        self._running = False
        self.reset()

    def _ticks_of(self, message: str) -> int:
        """Physics ticks in one cycle of ``message``."""
        return max(1, round(self.protocol.cycle_s(message) / self.tick_s))

    def reset(self) -> None:
        """Forget commands, counters and faults (a new episode); the world is not touched."""
        self.stats = EmulatorStats()
        self._counters: dict[str, AliveCounter] = {}
        self._sent_counters = dict.fromkeys(self.protocol.names(), 0)
        self._commands: dict[str, ArmCommand] = {side: ArmCommand() for side in ARM_SIDES}
        self._modes = dict.fromkeys(ARM_SIDES, Mode.HOVER)
        self._echo = dict.fromkeys(ARM_SIDES, 0)
        self._command_at: dict[str, float | None] = dict.fromkeys(ARM_SIDES)
        self._heartbeat_at: float | None = None
        self._bad: deque[float] = deque()
        self._changed = True
        self._shut_down = False
        self._fault = int(FaultCode.NONE)
        self._estop_active = False

    # ------------------------------------------------------------------ thread
    def start(self) -> None:
        """Start the controller's loop on its own thread; idempotent."""
        if self._thread is not None:
            return
        self._running = True
        self._thread = threading.Thread(target=self._loop, name="rtff-can-emulator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop, after reading what is still on the bus; idempotent.

        The world is no longer stepped, so the pads stay where they are.
        """
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
            self._drain()  # the host's last words (its SHUTDOWN heartbeat)

    @property
    def state(self) -> ControllerState:
        """The controller's state as its status reports it."""
        if self._fault:
            return ControllerState.FAULT
        if self._shut_down:
            return ControllerState.HOLDING
        if any(at is not None for at in self._command_at.values()):
            return ControllerState.RUNNING
        return ControllerState.READY

    def _loop(self) -> None:
        deadline = time.monotonic()
        tick = 0
        while self._running:
            now = time.monotonic()
            if now < deadline:
                time.sleep(deadline - now)
                now = time.monotonic()
            due = 1 + int((now - deadline) / self.tick_s)
            if due > 1:
                self.stats.overruns += 1
            due = min(due, self.config.max_catch_up_ticks)
            self._drain()
            self._watch(self.clock())
            with self.lock:
                if self._changed:
                    self.world.arms.send(
                        DualArmCommand(self._commands["left"], self._commands["right"])
                    )
                    self._changed = False
                self.world.step(due * self.tick_s)
                report = self._crosses(tick, due, self._state_every)
                states = self.world.arms.read() if report else None
            self.stats.ticks += due
            if states is not None:
                self._send_states(states)
            if self._crosses(tick, due, self._status_every):
                self._send_status()
            tick += due
            deadline += due * self.tick_s
            if now - deadline > self.tick_s:  # beyond catching up: the world falls behind
                deadline = now

    @staticmethod
    def _crosses(tick: int, due: int, every: int) -> bool:
        """Whether ticks ``tick .. tick + due - 1`` include a multiple of ``every``."""
        return (tick + due - 1) // every > (tick - 1) // every

    # ------------------------------------------------------------------ receiving
    def _drain(self) -> None:
        while True:
            message = self.bus.recv(timeout=0.0)
            if message is None:
                return
            self._handle(message, self.clock())

    def _handle(self, message: Any, now: float) -> None:
        try:
            frame = self.protocol.decode(message.arbitration_id, bytes(message.data))
        except FrameError:
            self._bad_frame(now)
            return
        counter = self._counters.get(frame.name)
        if counter is None:
            counter = self._counters[frame.name] = AliveCounter(self.protocol.cycle_s(frame.name))
        if not counter.accept(frame.counter, now):
            self._bad_frame(now)
            return
        if frame.name.startswith("CMD_"):
            self._on_command(frame.name[4:].lower(), frame.signals, frame.counter, now)
        elif frame.name == "HOST_HEARTBEAT":
            self._heartbeat_at = now
            if int(frame.signals["HostState"]) == HostState.SHUTDOWN:
                self._shut_down = True
                self._lift()
        elif frame.name == "HOST_ESTOP" and frame.signals["Active"]:
            self._latch(FaultCode.ESTOP, now)

    def _on_command(self, side: str, signals: dict, counter: int, now: float) -> None:
        mode = _mode_of(int(signals["Mode"]))
        twist = (float(signals["Vx"]), float(signals["Vy"]), float(signals["Wz"]))
        force = float(signals["ForceZ"])
        self._command_at[side] = now
        self._echo[side] = counter
        self.stats.record(now, side, mode, twist, force)
        if self._fault or self._shut_down:
            return
        if mode == Mode.LIFT:
            command = ArmCommand()
        elif mode == Mode.PRESS:
            command = ArmCommand(*twist, fz=force)
        else:
            command = ArmCommand(*twist)
        self._modes[side] = mode
        self._commands[side] = command
        self._changed = True

    def _bad_frame(self, now: float) -> None:
        self.stats.bad_frames += 1
        self._bad.append(now)
        while self._bad and self._bad[0] < now - self.config.frame_error_window_s:
            self._bad.popleft()
        if len(self._bad) >= self.config.frame_error_limit:
            self._latch(FaultCode.COMMAND_ERRORS, now)

    # ------------------------------------------------------------------ watchdogs
    def _watch(self, now: float) -> None:
        for fault in self.injected:
            if fault.window.active(now):
                if fault.estop and not self._estop_active:  # at once, then with each status
                    self._estop_active = True
                    self._send_estop()
                self._latch(fault.code, now)
        if self._fault or self._shut_down:
            return
        cfg = self.config
        for at in self._command_at.values():
            if at is not None and now - at > cfg.command_timeout_s:
                self._latch(FaultCode.COMMAND_TIMEOUT, now)
                return
        if self._heartbeat_at is not None and now - self._heartbeat_at > cfg.heartbeat_timeout_s:
            self._latch(FaultCode.HOST_HEARTBEAT_LOST, now)

    def _latch(self, code: int, now: float) -> None:
        """Latch fault ``code`` (the first one stays) and lift both pads."""
        if self._fault:
            return
        self._fault = code
        self.stats.fault = fault_name(code)
        self.stats.fault_at_s = now
        self._lift()

    def _lift(self) -> None:
        self._commands = {side: ArmCommand() for side in ARM_SIDES}
        self._modes = dict.fromkeys(ARM_SIDES, Mode.LIFT)
        self._changed = True

    # ------------------------------------------------------------------ sending
    def _send(self, name: str, signals: dict) -> None:
        import can

        counter = self._sent_counters[name]
        self._sent_counters[name] = (counter + 1) % COUNTER_MODULO
        frame_id, data = self.protocol.encode(name, signals, counter)
        with contextlib.suppress(can.CanError):  # a controller's loop outlives a lost frame
            self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def _send_states(self, states) -> None:
        for side in ARM_SIDES:
            suffix = side_suffix(side)
            parts = state_signals(states.side(side), self._echo[side], self._modes[side])
            for part in STATE_PARTS:
                self._send(f"{part}_{suffix}", parts[part])

    def _send_estop(self) -> None:
        self._send("CTRL_ESTOP", {"Active": 1, "Reason": _ESTOP_BUTTON})

    def _send_status(self) -> None:
        if self._estop_active:
            self._send_estop()
        self._send(
            "CTRL_STATUS",
            {
                "CtrlState": int(self.state),
                "FaultCode": int(self._fault),
                "LeftMode": int(self._modes["left"]),
                "RightMode": int(self._modes["right"]),
                "Overruns": self.stats.overruns % 256,
            },
        )


def _mode_of(value: int) -> Mode:
    """The mode a ``Mode`` signal names; an undefined value is the safe ``LIFT``."""
    try:
        return Mode(value)
    except ValueError:
        return Mode.LIFT
