"""The CAN link against the emulated cell: each bus fault's detection and outcome, a healthy run.

Run: ``.venv/bin/python -m benchmarks.bench_can`` (or ``python -m benchmarks can``).

Each fault case builds an emulated CAN cell (python-can's virtual bus, the controller emulator on
the wall clock), presses both pads and injects one bus fault from 0.5 s of the cell's clock
(the pads start 1.5 cm above the table, so they press by then). A case runs until the host's
link latches a fault and 0.5 s more, or, when none latches, until the fault clears and 0.5 s
more (1 s after a lasting fault's start). Over ``REPEATS`` runs its row gives: the detection time
(the host's latch from the fault's start, median and max), which side latched a fault first
(the host's link or the emulated controller), the host's fault (shortened), in how many runs
both pads were off the fabric 0.5 s after detection, the commands the emulator received from
50 ms after detection (the commands already on their way excepted) to 0.5 s after it that were
not the safe ``LIFT`` with zero twist, out of all it received then, and the outcome.

The healthy table is a 10 s pressing run without faults (the default cell): the host sender's
periods, overruns and jitter, the command round trip, the bus load it measured against the
protocol's budget (:func:`hardware.real.can.bus_load.bus_budget`), frames lost and the
emulator's late ticks.
"""

from __future__ import annotations

import functools
import gc
import os
import platform
import re
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from control.impedance import ImpedanceConfig, ImpedanceController
from hardware.cell import EpisodeStart
from hardware.interfaces import ArmCommand, DualArmCommand
from hardware.real.can.bus_faults import (
    BusFaultConfig,
    BusOff,
    ControllerEstop,
    ControllerFault,
    ErrorPassive,
    FrameCorruption,
    FrameDelay,
    FrameLoss,
    FrameReorder,
    HeartbeatStop,
)
from hardware.real.can.bus_load import bus_budget
from hardware.real.can.emulated_cell import EmulatedCanCell, EmulatedCanCellConfig
from hardware.real.can.protocol import FaultCode, Mode
from hardware.sim.physics import PhysicsConfig
from perception.template import TemplateMesh, default_template

START_S = 0.5
REPEATS = 3
SAFE_AFTER_S = 0.5  # the pads are looked at this long after detection
GRACE_S = 0.05  # commands already on their way at detection
LASTING_S = 1.0  # a lasting fault is given this long from its start
HEALTHY_S = 10.0
CONTROL_PERIOD_S = 0.05
OFF_FABRIC_N = 0.5
PRESS = DualArmCommand(ArmCommand(fz=4.0), ArmCommand(fz=4.0))
DEFAULT_PHYSICS = PhysicsConfig()
LOW_HOVER = PhysicsConfig(hover_height_m=0.015)


@dataclass(frozen=True)
class Case:
    """One injected fault."""

    name: str
    setting: str
    fault: BusFaultConfig

    @property
    def deadline_s(self) -> float:
        """When a run without a latched fault ends, on the cell's clock."""
        if self.fault.duration_s is None:
            return self.fault.start_s + LASTING_S
        return self.fault.end_s + SAFE_AFTER_S


def _cases() -> list[Case]:
    s = START_S
    return [
        Case("frame loss", "100 % to_host", FrameLoss(s, direction="to_host")),
        Case("frame loss", "100 % to_controller", FrameLoss(s, direction="to_controller")),
        Case("corruption", "100 % to_host", FrameCorruption(s, direction="to_host")),
        Case("corruption", "100 % to_controller", FrameCorruption(s, direction="to_controller")),
        Case("delay", "0.3 s to_host", FrameDelay(s, delay_s=0.3, direction="to_host")),
        Case("heartbeat stop", "to_host", HeartbeatStop(s, direction="to_host")),
        Case("heartbeat stop", "to_controller", HeartbeatStop(s, direction="to_controller")),
        Case("bus-off", "lasting", BusOff(s)),
        Case("error-passive", "lasting", ErrorPassive(s)),
        Case(
            "controller fault",
            "code 6 DRIVE_FAULT",
            ControllerFault(s, code=int(FaultCode.DRIVE_FAULT)),
        ),
        Case("controller e-stop", "lasting", ControllerEstop(s)),
        Case("reorder", "rate 0.5 to_host", FrameReorder(s, rate=0.5, direction="to_host")),
        Case("brief loss", "100 % both, 0.03 s", FrameLoss(s, 0.03)),
        Case("light loss", "10 % both, 1.5 s", FrameLoss(s, 1.5, rate=0.1)),
        Case("small delay", "0.02 s both, 1 s", FrameDelay(s, 1.0, delay_s=0.02)),
    ]


@dataclass(frozen=True)
class Run:
    """What one run of a case did (``fault`` '' when the link kept running)."""

    fault: str
    detected_ms: float | None = None
    first: str = ""
    pads_off: bool = False
    unsafe: int = 0
    late: int = 0

    @property
    def outcome(self) -> str:
        """``stopped safely``, ``stopped unsafely`` or ``kept running``."""
        if not self.fault:
            return "kept running"
        return "stopped safely" if self.pads_off and not self.unsafe else "stopped unsafely"


@functools.cache
def _template() -> TemplateMesh:
    return default_template()


@contextmanager
def running_cell(
    faults: list[BusFaultConfig], physics: PhysicsConfig = DEFAULT_PHYSICS
) -> Iterator[EmulatedCanCell]:
    """An emulated cell, started, with ``faults``; closed afterwards.

    Garbage is collected and frozen first, as the assembly does for a real-time cell.
    """
    gc.collect()
    gc.freeze()
    try:
        laws = ImpedanceController(ImpedanceConfig()), ImpedanceController(ImpedanceConfig())
        config = EmulatedCanCellConfig(bus_faults=faults, physics=physics)
        cell = config.build(_template(), laws, 1.0 / CONTROL_PERIOD_S, seed=0)
        cell.start(EpisodeStart(seed=0))
        try:
            yield cell
        finally:
            cell.close()
    finally:
        gc.unfreeze()


def press(cell: EmulatedCanCell, until_s: float, stop: Callable[[], bool] = lambda: False) -> None:
    """Send ``PRESS`` each control period until ``until_s`` on the cell's clock or ``stop()``."""
    while cell.now() < until_s and not stop():
        if not cell.fault():
            cell.arms.send(PRESS)
        time.sleep(CONTROL_PERIOD_S)


def run_case(case: Case) -> Run:
    """Run ``case`` once and measure it."""
    with running_cell([case.fault], LOW_HOVER) as cell:
        press(cell, case.deadline_s, stop=lambda: bool(cell.fault()))
        report = cell.bridge.report()
        if not report.fault:
            return Run("")
        press(cell, report.fault_at_s + SAFE_AFTER_S)
        with cell.emulator.lock:
            states = cell.world.arms.read()
        received = cell.emulator.stats.commands_received()
        controller_at = cell.emulator.stats.fault_at_s
    late = received[received["time_s"] > report.fault_at_s + GRACE_S]
    unsafe = (late["mode"] != Mode.LIFT) | np.any(late["twist"] != 0.0, axis=1)
    controller_first = controller_at is not None and controller_at < report.fault_at_s
    return Run(
        fault=report.fault,
        detected_ms=(report.fault_at_s - case.fault.start_s) * 1e3,
        first="controller" if controller_first else "host",
        pads_off=max(states.left.fz, states.right.fz) < OFF_FABRIC_N,
        unsafe=int(np.count_nonzero(unsafe)),
        late=len(late),
    )


def shorten(fault: str) -> str:
    """The host's fault without its prefix, its measured age and its parenthesised detail."""
    fault = re.sub(r" for \d+ ms", "", fault.removeprefix("CAN: "))
    return re.sub(r" \((limit|last)[^)]*\)$", "", fault)


def _tally(values: list[str]) -> str:
    counts = Counter(values)
    if len(counts) == 1:
        return values[0]
    return ", ".join(f"{value} ×{n}" for value, n in counts.most_common())


def fault_row(case: Case, runs: list[Run]) -> str:
    """A Markdown row of ``case`` from its runs."""
    stopped = [run for run in runs if run.fault]
    if stopped:
        detected = [run.detected_ms for run in stopped]
        detection = f"{np.median(detected):.0f} / {max(detected):.0f}"
        first = _tally([run.first for run in stopped])
        latched = _tally([shorten(run.fault) for run in stopped])
        pads_off = f"{sum(run.pads_off for run in stopped)}/{len(stopped)}"
        unsafe = f"{sum(run.unsafe for run in stopped)} / {sum(run.late for run in stopped)}"
    else:
        detection = first = latched = pads_off = unsafe = "—"
    outcome = _tally([run.outcome for run in runs])
    return (
        f"| {case.name} | {case.setting} | {detection} | {first} | {latched} | {pads_off} "
        f"| {unsafe} | {outcome} |"
    )


def _ms(values: tuple[float, ...] | None) -> str:
    return " / ".join(f"{v:.2f}" for v in values) if values else "—"


def healthy_rows() -> list[str]:
    """Markdown rows of a healthy pressing run of ``HEALTHY_S``."""
    with running_cell([]) as cell:
        press(cell, HEALTHY_S)
        link = cell.bridge.report()
        late_ticks = cell.emulator.stats.overruns
    budget = bus_budget(bitrate=cell.config.can.bitrate)
    return [
        f"| elapsed (s) | {link.elapsed_s:.2f} |",
        f"| fault | {link.fault or '—'} |",
        f"| sender periods | {link.sender_periods} |",
        f"| sender overruns | {link.sender_overruns} |",
        f"| sender jitter p50 / p99 / max (ms) | {_ms(link.sender_jitter_ms)} |",
        f"| round trip p50 / p99 (ms) | {_ms(link.round_trip_ms)} ({link.round_trips} trips) |",
        f"| bus load measured (%) | {100 * link.bus_load:.2f} |",
        f"| bus load budget nominal / worst (%) | {100 * budget.load_nominal:.2f} / "
        f"{100 * budget.load_worst:.2f} |",
        f"| frames sent / received / lost / bad | {link.frames_sent} / {link.frames_received} / "
        f"{link.frames_lost} / {link.bad_frames} |",
        f"| emulator late ticks | {late_ticks} |",
    ]


def main() -> None:
    """Print a row per fault case, then the healthy link's table."""
    machine = platform.processor() or platform.machine()
    print(f"Machine: {machine}, {os.cpu_count()} CPUs; faults from {START_S} s, {REPEATS} runs.")
    print()
    print(
        "| fault | injected | detected after (ms, median / max) | latched first | host's fault "
        f"| pads off {SAFE_AFTER_S} s after | unsafe / all commands after | outcome |"
    )
    print("|---|---|---:|---|---|---:|---:|---|")
    for case in _cases():
        print(fault_row(case, [run_case(case) for _ in range(REPEATS)]), flush=True)
    print()
    print(f"Healthy link, {HEALTHY_S:g} s pressing:")
    print()
    print("| metric | value |")
    print("|---|---|")
    for row in healthy_rows():
        print(row)


if __name__ == "__main__":
    main()
