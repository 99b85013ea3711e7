"""The one runtime loop of every cell: tick the tree on the cell's clock, targets in turn.

:func:`run_targets` writes each target to the blackboard (``/task/target``) and ticks the tree
once per control period until the tree finishes (Done, or a safety stop) or the target's time
runs out, then goes on to the next target without rebuilding anything. A simulated cell is
stepped after every tick, so a run is a pure function of its config; a real cell lives on the wall
clock and the loop sleeps to each period's deadline (:class:`WallClock`), counting the periods
whose tick overran it.

The estimator runs at its own rate behind an :class:`~perception.estimator.EstimateSource`:
:class:`SimTimeEstimates` calls it in sim time on the tick that is due (deterministic);
:class:`ThreadedEstimates` runs it on its own thread and the tree reads the latest estimate
without waiting. :func:`estimate_source` picks the one that fits the cell.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import py_trees

from behaviors import keys
from hardware.cell import Cell
from hardware.interfaces import DualArmState, RgbdFrame
from perception.estimator import EstimateSource, FabricEstimate, FabricStateEstimator

Status = py_trees.common.Status

_TIME_EPSILON_S = 1e-9
WARM_UP_RUNS = 5
"""The most runs :meth:`ThreadedEstimates.warm_up` makes."""


class SimTimeEstimates:
    """Runs the estimator in the tick that is due, at ``rate_hz`` of the cell's (sim) time.

    The estimator runs on the first tick and then whenever ``1 / rate_hz`` has passed since its
    last due time, so the schedule depends on sim time only. A call that yields nothing keeps
    the previous estimate. An estimator that raises is counted in :attr:`errors` (the last error
    in :attr:`last_error`) and yields nothing, so the tree sees the estimate age and its guards
    act, as with :class:`ThreadedEstimates`.

    Args:
        estimator: the fabric-state estimator.
        rate_hz: its rate, Hz.
    """

    def __init__(self, estimator: FabricStateEstimator, rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz}")
        self.estimator = estimator
        self.period_s = 1.0 / rate_hz
        self.latest = _Latest()
        self.errors = 0
        self.last_error: BaseException | None = None
        self._next_due: float | None = None

    def reset(self) -> None:  # noqa: D102
        self.estimator.reset()
        self.latest = _Latest()
        self._next_due = None

    def update(  # noqa: D102
        self, frame: RgbdFrame, arms: DualArmState, now: float, target: np.ndarray
    ) -> FabricEstimate | None:
        if self._next_due is None:
            self._next_due = now
        if now >= self._next_due - _TIME_EPSILON_S:
            while self._next_due <= now + _TIME_EPSILON_S:
                self._next_due += self.period_s
            try:
                estimate = self.estimator.estimate(frame, arms, now, target)
            except Exception as error:  # a fault is the tree's to see, as an ageing estimate
                estimate = None
                self.errors += 1
                self.last_error = error
            self.latest.offer(estimate, target)
        return self.latest.against(target)


class ThreadedEstimates:
    """Runs the estimator on its own thread on the newest observation, at most at ``rate_hz``.

    :meth:`update` hands over the newest observation and returns the latest finished estimate at
    once; it never waits for the estimator. An estimator that raises is counted in
    :attr:`errors` (the last one in :attr:`last_error`) and the thread goes on with the next
    observation, so the tree sees the estimate age and its guards act.

    Args:
        estimator: the fabric-state estimator (used by the worker thread only).
        rate_hz: the most estimates per second of wall time.
        clock: monotonic time in seconds.
    """

    def __init__(
        self,
        estimator: FabricStateEstimator,
        rate_hz: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz}")
        self.estimator = estimator
        self.period_s = 1.0 / rate_hz
        self.clock = clock
        self.errors = 0
        self.last_error: BaseException | None = None
        self.estimates = 0
        self.runs = 0
        self.last_run_s = 0.0
        self._latest = _Latest()
        self._pending: tuple[RgbdFrame, DualArmState, float, np.ndarray] | None = None
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stopped = False
        self._generation = 0
        self._thread = threading.Thread(target=self._work, name="rtff-estimator", daemon=True)
        self._thread.start()

    def reset(self) -> None:  # noqa: D102
        with self._lock:
            self._generation += 1
            self._latest = _Latest()
            self._pending = None  # the worker resets the estimator before its next estimate

    def update(  # noqa: D102
        self, frame: RgbdFrame, arms: DualArmState, now: float, target: np.ndarray
    ) -> FabricEstimate | None:
        with self._lock:
            self._pending = (frame, arms, now, target)
            self._wake.notify_all()
            return self._latest.against(target)

    def warm_up(
        self, frame: RgbdFrame, arms: DualArmState, now: float, target: np.ndarray
    ) -> list[float]:
        """Run the estimator on its thread on one observation until a run keeps the rate.

        A learned estimator's first runs on a thread pay for lazy initialisation (the model's
        first passes, the thread's own pools) and take several periods; on the wall clock the
        first estimate would age past the Safety branch's limit before the next one is done. So
        a real-time run warms it up before its loop, at most :data:`WARM_UP_RUNS` times, and
        then starts afresh (:meth:`reset`).

        Returns:
            The durations of the runs on the worker thread, s.
        """
        durations = []
        for _ in range(WARM_UP_RUNS):
            with self._lock:
                runs, errors = self.runs, self.errors
                self._pending = (frame, arms, now, target)
                self._wake.notify_all()
                while self.runs == runs and not self._stopped:
                    self._wake.wait()
                durations.append(self.last_run_s)
                failed = self.errors > errors
            if failed or durations[-1] <= self.period_s:
                break
        self.reset()
        return durations

    def close(self) -> None:
        """Stop the worker thread (waits for a running estimate to finish)."""
        with self._lock:
            self._stopped = True
            self._wake.notify()
        self._thread.join()

    def _work(self) -> None:
        next_start = self.clock()
        reset_for = 0
        while True:
            with self._lock:
                while self._pending is None and not self._stopped:
                    self._wake.wait()
                if self._stopped:
                    return
                frame, arms, now, target = self._pending
                self._pending = None
                generation = self._generation
            if generation != reset_for:
                self.estimator.reset()
                reset_for = generation
            started = time.perf_counter()
            try:
                estimate = self.estimator.estimate(frame, arms, now, target)
            except Exception as error:  # a fault is the tree's to see, as an ageing estimate
                estimate = None
                with self._lock:
                    self.errors += 1
                    self.last_error = error
            with self._lock:
                if estimate is not None and generation == self._generation:
                    self._latest.offer(estimate, target)
                    self.estimates += 1
                self.last_run_s = time.perf_counter() - started
                self.runs += 1
                self._wake.notify_all()
            next_start += self.period_s
            pause = next_start - self.clock()
            if pause > 0:
                time.sleep(pause)
            else:
                next_start = self.clock()


class _Latest:
    """The latest estimate and the target it is measured against."""

    def __init__(self) -> None:
        self.estimate: FabricEstimate | None = None
        self.target: np.ndarray | None = None

    def offer(self, estimate: FabricEstimate | None, target: np.ndarray) -> None:
        """Keep ``estimate`` (made against ``target``) unless it is None."""
        if estimate is not None:
            self.estimate, self.target = estimate, target

    def against(self, target: np.ndarray) -> FabricEstimate | None:
        """The latest estimate, re-measured against ``target`` when the target has changed."""
        if self.estimate is not None and target is not self.target:
            self.estimate, self.target = self.estimate.against(target), target
        return self.estimate


def estimate_source(cell: Cell, estimator: FabricStateEstimator, rate_hz: float) -> EstimateSource:
    """The estimate source that fits ``cell``: threaded on the wall clock, else in sim time."""
    return (
        ThreadedEstimates(estimator, rate_hz)
        if cell.realtime
        else SimTimeEstimates(estimator, rate_hz)
    )


@dataclass(frozen=True)
class OverrunReport:
    """How well a wall-clock loop held its period.

    Attributes:
        periods: periods waited for.
        overruns: periods whose tick took longer than the period.
        worst_overrun_s: the largest excess of a tick over the period, s.
        p99_tick_s: 99th percentile of the ticks' durations, s.
    """

    periods: int
    overruns: int
    worst_overrun_s: float
    p99_tick_s: float


class WallClock:
    """Paces a loop to a fixed period of wall time and measures each period's overrun.

    :meth:`wait` ends a period: it sleeps until the period's deadline, or, when the tick overran
    it, counts the overrun and starts the next period at once (it does not try to catch up).

    Args:
        period_s: the period, s.
        clock: monotonic time in seconds.
        sleep: sleeps for a number of seconds.
    """

    def __init__(
        self,
        period_s: float,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be finite and > 0, got {period_s}")
        self.period_s = period_s
        self.clock = clock
        self.sleep = sleep
        self._start: float | None = None
        self._ticks: list[float] = []
        self._worst = 0.0
        self._overruns = 0

    def start(self) -> None:
        """Begin the first period now."""
        self._start = self.clock()

    def wait(self) -> None:
        """End the current period (see the class)."""
        if self._start is None:
            self.start()
        now = self.clock()
        tick = now - self._start
        self._ticks.append(tick)
        deadline = self._start + self.period_s
        if now > deadline:
            self._overruns += 1
            self._worst = max(self._worst, now - deadline)
            self._start = now
        else:
            self.sleep(deadline - now)
            self._start = deadline

    def report(self) -> OverrunReport:
        """The periods so far."""
        ticks = np.asarray(self._ticks, dtype=float)
        p99 = float(np.percentile(ticks, 99)) if len(ticks) else 0.0
        return OverrunReport(len(ticks), self._overruns, self._worst, p99)


class ControlTime:
    """Time on the control loop's schedule: ticks run times the period, from 0.

    An operator's device reads this clock rather than the wall clock, so a key script is
    replayed tick for tick: the same session on a loaded machine as on an idle one, where the
    wall clock would move the presses of overrun periods into later ticks.

    Args:
        period_s: the control period, s.
    """

    def __init__(self, period_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be finite and > 0, got {period_s}")
        self.period_s = period_s
        self._ticks = 0

    def __call__(self) -> float:
        """The scheduled time of the current tick, s."""
        return self._ticks * self.period_s

    def advance(self) -> None:
        """One more tick has run."""
        self._ticks += 1


@dataclass(frozen=True)
class TargetRun:
    """How the loop ended one target.

    Attributes:
        index: position of the target in the task.
        ticks: ticks run for it.
        finished: the tree finished (Done or a safety stop) rather than the time running out.
        fault: the latched safety fault, '' if none.
        stopped: ``until`` ended it.
    """

    index: int
    ticks: int
    finished: bool
    fault: str
    stopped: bool = False


@dataclass(frozen=True)
class RuntimeResult:
    """What the loop did.

    Attributes:
        targets: one :class:`TargetRun` per target reached or tried.
        timing: how the wall clock held its period (real-time cells), else None.
    """

    targets: list[TargetRun]
    timing: OverrunReport | None


TickCallback = Callable[[int], None]
"""Called after every tick with the index of the current target."""


def run_targets(
    cell: Cell,
    tree: py_trees.trees.BehaviourTree,
    targets: Sequence[np.ndarray],
    period_s: float,
    timeout_s: float,
    on_tick: TickCallback | None = None,
    clock: WallClock | None = None,
    until: Callable[[], bool] | None = None,
    on_end: Callable[[TargetRun], None] | None = None,
) -> RuntimeResult:
    """Bring the panel to each target in turn; stops early at a safety stop.

    Args:
        cell: the cell the tree was set up with.
        tree: the set-up behaviour tree.
        targets: (N, 3) target meshes, in order.
        period_s: the control period, s.
        timeout_s: time allowed for each target, s.
        on_tick: called after every tick (observers, progress, recording).
        clock: paces a real-time cell (default: a :class:`WallClock` of ``period_s``); unused
            for a simulated cell.
        until: checked before every tick; True ends the current target there (an observer's
            stop condition, e.g. the handoff condition on the true mesh).
        on_end: called when a target ends, before the next one begins.

    Returns:
        One :class:`TargetRun` per target reached or tried, and the wall clock's overruns.
    """
    board = py_trees.blackboard.Client(name="runtime")
    keys.register(board, writes=(keys.TARGET,), reads=(keys.FAULT,))
    if cell.realtime:
        clock = clock or WallClock(period_s)
        clock.start()
    runs = _run_each(cell, tree, board, targets, period_s, timeout_s, on_tick, clock, until, on_end)
    return RuntimeResult(runs, clock.report() if cell.realtime else None)


def _run_each(
    cell: Cell,
    tree: py_trees.trees.BehaviourTree,
    board: py_trees.blackboard.Client,
    targets: Sequence[np.ndarray],
    period_s: float,
    timeout_s: float,
    on_tick: TickCallback | None,
    clock: WallClock | None,
    until: Callable[[], bool] | None,
    on_end: Callable[[TargetRun], None] | None,
) -> list[TargetRun]:
    """The loop of :func:`run_targets` over the targets."""
    runs = []
    for index, target in enumerate(targets):
        if index > 0:  # the last tick ended the previous target; the next starts a period later
            tree.root.stop(Status.INVALID)
            cell.advance()
            if cell.realtime:
                clock.wait()
        keys.write(board, keys.TARGET, target)
        ticks, finished, stopped = 0, False, False
        for _ in range(round(timeout_s / period_s)):
            if until is not None and until():
                stopped = True
                break
            tree.tick()
            ticks += 1
            if on_tick is not None:
                on_tick(index)
            if tree.root.status == Status.SUCCESS:
                finished = True
                break
            cell.advance()
            if cell.realtime:
                clock.wait()
        fault = keys.read(board, keys.FAULT) or ""
        runs.append(TargetRun(index, ticks, finished, fault, stopped))
        if on_end is not None:
            on_end(runs[-1])
        if fault:
            break
    return runs
