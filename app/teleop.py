"""Teleoperation of a cell on the wall clock (``rtff teleop``) and the operator it is built from.

An operator (:class:`Operator`) reads the teleoperation device once per tick
(:mod:`hardware.teleop.device`), maps the reading to the arms' command
(:class:`~control.teleop.TeleopMapping`) and offers it to the tree through a coarse policy
(:class:`~control.teleop.OperatorPolicy`). The tree is the method's in its coarse-only form
(Safety ▸ Done after the time limit ▸ CoarsePhase), so the operator's command passes through the
same controller (safety filter and smoothers, with the run's config) and Safety branch as a
policy's, and the coarse leaf holds still while the fabric estimate is missing or stale.

:func:`run_teleop` runs a session: the cell on the wall clock (a simulated cell with
``realtime``: the runtime sleeps to each 20 Hz deadline and counts the ticks that overran it,
and the estimator runs on its own thread), until the operator quits, the time runs out or the
Safety branch stops it; then both pads are lifted, also after ctrl-c. Demonstrations recorded
by teleoperation use the same operator (:mod:`app.demonstrations`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import py_trees

from app.config import RunConfig
from app.runtime import ControlTime, OverrunReport, WallClock
from behaviors import keys
from control.controller import DualArmController
from control.teleop import OperatorPolicy, TeleopMapping, TeleopMappingConfig
from hardware.cell import Cell
from hardware.interfaces import DualArmCommand, DualArmState
from hardware.sim.cell import SimCellConfig
from hardware.teleop.device import (
    TeleopDevice,
    TeleopDeviceConfig,
    TeleopEvent,
    TeleopReading,
)
from hardware.teleop.keyboard import KeyboardConfig
from perception.estimator import FabricEstimate
from perception.metrics import flatness, mean_alignment_error_norm

LIFT_TIMEOUT_S = 2.0
"""Longest time the end of a session waits for both pads to lift, s."""


@dataclass(frozen=True)
class TeleopConfig:
    """The operator's device and how its readings become commands.

    Attributes:
        device: the device (``type: keyboard | spacemouse``).
        mapping: limits, dead zone, expo and the deadman's release behaviour.
    """

    device: TeleopDeviceConfig = field(default_factory=KeyboardConfig)
    mapping: TeleopMappingConfig = field(default_factory=TeleopMappingConfig)

    @property
    def demonstrator(self) -> str:
        """``teleop-<device kind>``, as a demonstration's metadata names its demonstrator."""
        return "teleop-" + TeleopDeviceConfig.get_choice_name(type(self.device))

    def check_within(self, run: RunConfig) -> None:
        """Refuse mapping limits above the run's safety filter.

        Raises:
            ValueError: names ``teleop.mapping.<key>`` and the limit.
        """
        try:
            self.mapping.check_within(run.controller.safety)
        except ValueError as error:
            raise ValueError(f"teleop.mapping.{error}") from None


@dataclass(frozen=True)
class TeleopSessionConfig:
    """What ``rtff teleop`` runs.

    Attributes:
        run: the run the session is built from (cell, panel, estimator, tree, controller); the
            task's seed makes the wrinkled start and the target, its ``timeout_s`` is the
            session's length.
        teleop: the operator's device and mapping.
    """

    run: RunConfig = field(default_factory=RunConfig)
    teleop: TeleopConfig = field(default_factory=TeleopConfig)

    def __post_init__(self) -> None:
        self.teleop.check_within(self.run)


def teleop_run_config(run: RunConfig, duration_s: float) -> RunConfig:
    """``run`` as an operator drives it: coarse phase only for ``duration_s``, on the wall clock.

    A simulated cell is paced by the wall clock (``realtime``); a real cell already is.
    """
    cell = run.cell
    if isinstance(cell, SimCellConfig):
        cell = replace(cell, realtime=True)
    return replace(
        run,
        cell=cell,
        tree=replace(run.tree, visual_servo=False, coarse_only_duration_s=duration_s),
        task=replace(run.task, timeout_s=duration_s),
        recording=replace(run.recording, path=None, viewer=None),
    )


class Operator:
    """The operator's side of a tick: read the device, map it, offer the command to the tree.

    Args:
        device: the connected teleoperation device.
        mapping: readings to commands.
    """

    def __init__(self, device: TeleopDevice, mapping: TeleopMapping) -> None:
        self.device = device
        self.mapping = mapping
        self.policy = OperatorPolicy()
        self.reading = TeleopReading()
        self.command = DualArmCommand()

    def poll(self) -> frozenset[TeleopEvent]:
        """Read the device once and offer its command; the operator's events of this tick."""
        self.reading = self.device.read()
        self.command = self.mapping.command(self.reading)
        self.policy.offer(self.command)
        return self.reading.events

    def start(self) -> None:
        """Begin an episode: the pads start lifted, whatever the last episode held."""
        self.mapping.reset()
        self.command = DualArmCommand()
        self.policy.offer(self.command)


@dataclass(frozen=True)
class TeleopStatus:
    """What the status line shows after one tick.

    Attributes:
        time_s: the cell's time, s.
        enabled: the deadman of (left, right).
        pad_xy_m: measured ``(x, y)`` of the (left, right) pad in Σw, m.
        force_n: measured ``F_z`` of (left, right), N.
        desired_force_n: the operator's desired ``F_z^d`` of (left, right), N.
        error_m: ``‖ē‖`` against the target (the true mesh in simulation, else the estimate), m;
            NaN before the first estimate.
        flatness: ``Φ`` of the same mesh; NaN before the first estimate.
        source: ``truth`` or ``estimate``: which mesh the two values are of.
        fault: the device's fault, '' if none.
        feedback: what the tree's active leaf says.
    """

    time_s: float
    enabled: tuple[bool, bool]
    pad_xy_m: tuple[tuple[float, float], tuple[float, float]]
    force_n: tuple[float, float]
    desired_force_n: tuple[float, float]
    error_m: float
    flatness: float
    source: str
    fault: str
    feedback: str

    def line(self) -> str:
        """The status as one line."""
        deadman = ("L" if self.enabled[0] else "-") + ("R" if self.enabled[1] else "-")
        text = (
            f"t={self.time_s:6.1f} s  deadman {deadman}  F_z L {self.force_n[0]:4.1f}/"
            f"{self.desired_force_n[0]:4.1f} N  R {self.force_n[1]:4.1f}/"
            f"{self.desired_force_n[1]:4.1f} N  ‖ē‖={self.error_m * 1e3:6.1f} mm  "
            f"Φ={self.flatness:.3f} ({self.source})"
        )
        return text + (f"  DEVICE FAULT: {self.fault}" if self.fault else f"  {self.feedback}")


def tick_status(
    cell: Cell,
    operator: Operator,
    target: np.ndarray,
    feedback: str,
    estimate: FabricEstimate | None,
) -> TeleopStatus:
    """The status after a tick (see :class:`TeleopStatus`); ``estimate`` serves a real cell."""
    arms: DualArmState = cell.arms.read()
    if cell.observer is not None:
        vertices, source = cell.observer.vertices(), "truth"
    else:
        vertices, source = (None if estimate is None else estimate.vertices), "estimate"
    error = math.nan if vertices is None else mean_alignment_error_norm(vertices, target)
    phi = math.nan if vertices is None else flatness(vertices)
    reading, command = operator.reading, operator.command
    return TeleopStatus(
        time_s=cell.now(),
        enabled=(reading.left.enabled, reading.right.enabled),
        pad_xy_m=tuple(
            (float(arm.position[0]), float(arm.position[1])) for arm in (arms.left, arms.right)
        ),
        force_n=(arms.left.fz, arms.right.fz),
        desired_force_n=(command.left.fz, command.right.fz),
        error_m=error,
        flatness=phi,
        source=source,
        fault=reading.fault,
        feedback=feedback,
    )


def active_feedback(tree: py_trees.trees.BehaviourTree) -> str:
    """What the active leaf of the tree's ``Tasks`` selector says ('' before the first tick)."""
    tasks = next((node for node in tree.root.iterate() if node.name == "Tasks"), None)
    tip = None if tasks is None else tasks.tip()
    return "" if tip is None else tip.feedback_message


def lift_pads(
    cell: Cell,
    controller: DualArmController,
    lifted_force_n: float,
    period_s: float,
    clock: WallClock | None = None,
) -> bool:
    """Lift both pads in place through the controller; whether both were seen lifted.

    Sends the lift (zero twists, ``F_z^d = 0``) every period until both pads feel an ``F_z``
    below ``lifted_force_n``, for at most :data:`LIFT_TIMEOUT_S`.
    """
    lift = DualArmCommand()
    for _ in range(max(1, round(LIFT_TIMEOUT_S / period_s))):
        try:
            arms = cell.arms.read()
        except Exception:  # a lost arm: send the lift without waiting to see it
            cell.arms.send(lift)
            return False
        if arms.left.fz < lifted_force_n and arms.right.fz < lifted_force_n:
            return True
        try:
            command = controller.step(lift, arms).command
        except Exception:  # the controller failed: lift at once, without a profile
            command = lift
        cell.arms.send(command)
        cell.advance()
        if cell.realtime and clock is not None:
            clock.wait()
    return False


@dataclass(frozen=True)
class TeleopSummary:
    """How a session ended.

    Attributes:
        ended_by: ``quit``, ``time`` (the session's length ran out), ``safety: <fault>`` or
            ``interrupted``.
        ticks: control ticks run.
        sim_time_s: the cell's time at the end, s.
        lifted: both pads were seen lifted at the end.
        timing: how the wall clock held the control period.
        final: the last status.
    """

    ended_by: str
    ticks: int
    sim_time_s: float
    lifted: bool
    timing: OverrunReport | None
    final: TeleopStatus | None


def run_teleop(
    config: TeleopSessionConfig,
    device: TeleopDevice | None = None,
    wall_clock: WallClock | None = None,
    on_status: Callable[[TeleopStatus], None] | None = None,
    on_start: Callable[[str], None] | None = None,
) -> TeleopSummary:
    """Drive the cell by teleoperation on the wall clock until quit, time-out or a safety stop.

    Args:
        config: the session.
        device: the teleoperation device (default: built from ``config.teleop.device`` on the
            control loop's :class:`~app.runtime.ControlTime`); connected and disconnected here.
        wall_clock: paces the loop (default: a :class:`~app.runtime.WallClock` of the control
            period).
        on_status: called after every tick with the status.
        on_start: called once the cell is built, with what the operator needs to know (the
            device's controls, the target).

    Raises:
        TeleopDeviceError: the device cannot be opened (one line); the cell is not built.
        ValueError: the config cannot be built.
    """
    from app.assembly import assemble
    from app.runtime import run_targets

    run_config = teleop_run_config(config.run, config.run.task.timeout_s)
    period = run_config.control_period_s
    wall_clock = wall_clock or WallClock(period)
    control_time = ControlTime(period)
    device = device or config.teleop.device.build(control_time)
    operator = Operator(device, TeleopMapping(config.teleop.mapping))
    with device:
        run = assemble(run_config, wrap_coarse=lambda _configured: operator.policy)
        ticks, ended = [0], ["time"]
        last: list[TeleopStatus] = []
        board = py_trees.blackboard.Client(name="teleop")
        keys.register(board, reads=(keys.ESTIMATE,))
        try:
            if on_start is not None:
                target = run.targets[0]
                on_start(
                    f"{device.describe()}\ntarget          x={target.x:+.3f} m, "
                    f"y={target.y:+.3f} m, yaw={target.yaw_deg:.0f}°"
                )

            def until() -> bool:
                if TeleopEvent.QUIT in operator.poll():
                    ended[0] = "quit"
                    return True
                return False

            def on_tick(_: int) -> None:
                ticks[0] += 1
                control_time.advance()
                estimate = keys.read(board, keys.ESTIMATE)
                text = active_feedback(run.tree)
                status = tick_status(run.cell, operator, run.target_meshes[0], text, estimate)
                last[:] = [status]
                if on_status is not None:
                    on_status(status)

            result = run_targets(
                run.cell,
                run.tree,
                run.target_meshes,
                period,
                run_config.task.timeout_s,
                on_tick=on_tick,
                clock=wall_clock,
                until=until,
            )
            fault = result.targets[0].fault
            if fault:
                ended[0] = f"safety: {fault}"
        except KeyboardInterrupt:
            ended[0] = "interrupted"
            raise
        finally:
            lifted = lift_pads(
                run.cell,
                run.controller,
                run_config.tree.safety.lifted_force_n,
                period,
                wall_clock,
            )
            sim_time = run.cell.now()
            run.close()
    return TeleopSummary(
        ended[0], ticks[0], sim_time, lifted, wall_clock.report(), last[0] if last else None
    )
