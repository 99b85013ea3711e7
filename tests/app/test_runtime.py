"""The runtime loop on the wall clock with a fake cell, and the estimate sources."""

import threading
import time

import numpy as np
import py_trees
import pytest

from app.runtime import (
    WARM_UP_RUNS,
    SimTimeEstimates,
    ThreadedEstimates,
    WallClock,
    run_targets,
)
from behaviors import keys
from hardware.interfaces import ArmState, DualArmState
from perception.estimator import FabricEstimate

TARGET = np.zeros((4, 3))
ARMS = DualArmState(ArmState(np.zeros(3)), ArmState(np.zeros(3)))


class FakeClock:
    """Monotonic time that only sleeping (or a slow tick) advances."""

    def __init__(self) -> None:
        self.now = 0.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


class FakeRealCell:
    realtime = True
    observer = None
    pad_radius_m = 0.025

    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock
        self.advanced = 0

    def now(self) -> float:
        return self.clock.now

    def advance(self) -> None:
        self.advanced += 1


class TimedLeaf(py_trees.behaviour.Behaviour):
    """Takes the given seconds of (fake) time per tick; succeeds after ``ticks`` ticks."""

    def __init__(self, clock: FakeClock, durations: list[float]) -> None:
        super().__init__("TimedLeaf")
        self.clock, self.durations, self.count = clock, durations, 0
        self.targets = []
        self.board = keys.attach(self, reads=(keys.TARGET,))

    def update(self):
        self.targets.append(keys.read(self.board, keys.TARGET))
        self.clock.now += self.durations[self.count]
        self.count += 1
        done = self.count == len(self.durations)
        return py_trees.common.Status.SUCCESS if done else py_trees.common.Status.RUNNING


def test_the_wall_clock_holds_the_period_and_counts_overruns():
    py_trees.blackboard.Blackboard.clear()
    clock = FakeClock()
    durations = [0.01, 0.02, 0.07, 0.01, 0.12, 0.01]  # two ticks overrun a 50 ms period
    leaf = TimedLeaf(clock, durations)
    tree = py_trees.trees.BehaviourTree(leaf)
    wall = WallClock(0.05, clock=clock, sleep=clock.sleep)
    result = run_targets(FakeRealCell(clock), tree, [TARGET], 0.05, 10.0, clock=wall)
    runs, report = result.targets, result.timing
    assert runs[0].finished and runs[0].ticks == len(durations)
    assert report == wall.report()
    assert report.periods == len(durations) - 1  # the last tick ends the target
    assert report.overruns == 2
    assert report.worst_overrun_s == pytest.approx(0.07)
    assert clock.sleeps == pytest.approx(
        [0.04, 0.03, 0.04]
    )  # to each deadline; none after overruns
    assert report.p99_tick_s == pytest.approx(np.percentile([0.01, 0.02, 0.07, 0.01, 0.12], 99))
    assert all(t is TARGET for t in leaf.targets)  # the runtime wrote the task's target


def test_a_wall_clock_period_is_held_in_real_time():
    wall = WallClock(0.02)
    wall.start()
    started = time.monotonic()
    for _ in range(5):
        wall.wait()
    assert time.monotonic() - started >= 5 * 0.02 - 1e-3
    assert wall.report().periods == 5


class SlowEstimator:
    """Blocks until released, then returns a flat estimate stamped with the observation time."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.calls = 0
        self.resets = 0

    def reset(self) -> None:
        pass

    def estimate(self, frame, arms, time, target):
        self.calls += 1
        assert self.release.wait(5.0)
        return FabricEstimate.from_vertices(target + 0.001, target, time)


def test_the_threaded_estimate_is_read_without_waiting_for_the_estimator():
    estimator = SlowEstimator()
    source = ThreadedEstimates(estimator, rate_hz=1000.0)
    try:
        started = time.monotonic()
        for tick in range(20):
            assert source.update(None, ARMS, tick * 0.05, TARGET) is None  # still running
        assert time.monotonic() - started < 1.0  # twenty reads never waited for the estimator
        estimator.release.set()
        deadline = time.monotonic() + 5.0
        latest = None
        while latest is None and time.monotonic() < deadline:
            latest = source.update(None, ARMS, 1.0, TARGET)
            time.sleep(0.005)
        assert latest is not None and latest.timestamp in (0.0, 0.95, 1.0)
        assert latest.mean_error_norm == pytest.approx(np.sqrt(3) * 0.001)
    finally:
        source.close()


def test_an_estimator_that_raises_is_counted_and_the_thread_goes_on():
    class Failing(SlowEstimator):
        def estimate(self, frame, arms, time, target):
            self.calls += 1
            if self.calls == 1:
                raise RuntimeError("camera glitch")
            return FabricEstimate.from_vertices(target, target, time)

    source = ThreadedEstimates(Failing(), rate_hz=1000.0)
    try:
        deadline = time.monotonic() + 5.0
        latest = None
        while latest is None and time.monotonic() < deadline:
            latest = source.update(None, ARMS, time.monotonic(), TARGET)
            time.sleep(0.005)
        assert latest is not None
        assert source.errors == 1 and "camera glitch" in str(source.last_error)
    finally:
        source.close()


def test_sim_time_estimates_run_at_their_rate_and_follow_a_new_target():
    class Counting:
        def __init__(self):
            self.times = []

        def reset(self):
            self.times.clear()

        def estimate(self, frame, arms, time, target):
            self.times.append(time)
            return FabricEstimate.from_vertices(target, target, time)

    estimator = Counting()
    source = SimTimeEstimates(estimator, rate_hz=10.0)
    source.reset()
    for tick in range(10):
        latest = source.update(None, ARMS, round(tick * 0.05, 9), TARGET)
    assert estimator.times == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert latest.mean_error_norm == 0.0
    moved = TARGET + [0.1, 0.0, 0.0]
    again = source.update(None, ARMS, 0.5 - 0.025, moved)  # not due: the kept estimate, re-measured
    assert again.timestamp == pytest.approx(0.4) and again.mean_error_norm == pytest.approx(0.1)


def test_a_simulated_cell_paced_by_the_wall_clock_runs_the_real_time_path():
    from app.config import RunConfig, TaskConfig
    from app.run_episode import run_task
    from hardware.sim.cell import SimCellConfig
    from perception.estimator import OracleConfig

    config = RunConfig(
        cell=SimCellConfig(realtime=True),
        estimator=OracleConfig(),
        task=TaskConfig(seed=6, timeout_s=0.5),
    )
    started = time.monotonic()
    task = run_task(config)
    assert time.monotonic() - started >= 0.45  # ten periods of 50 ms of wall time
    assert task.timing is not None and task.timing.periods == 10
    episode = task.episodes[0]
    assert episode.ended_by == "timeout" and len(episode.trace) == 10


class TargetCounter(py_trees.behaviour.Behaviour):
    """Succeeds on its third tick for each target; records the target it saw every tick."""

    def __init__(self) -> None:
        super().__init__("TargetCounter")
        self.seen, self.ticks = [], 0
        self.board = keys.attach(self, reads=(keys.TARGET,))

    def initialise(self) -> None:
        self.ticks = 0

    def update(self):
        self.seen.append(keys.read(self.board, keys.TARGET))
        self.ticks += 1
        return py_trees.common.Status.SUCCESS if self.ticks == 3 else py_trees.common.Status.RUNNING


class FakeSimCell:
    realtime = False
    observer = None
    pad_radius_m = 0.025

    def __init__(self) -> None:
        self.advanced = 0

    def now(self) -> float:
        return self.advanced * 0.05

    def advance(self) -> None:
        self.advanced += 1


def test_targets_are_written_in_turn_and_each_starts_a_period_after_the_last_done():
    py_trees.blackboard.Blackboard.clear()
    leaf, cell = TargetCounter(), FakeSimCell()
    targets = [TARGET, TARGET + 1.0, TARGET + 2.0]
    ended = []
    result = run_targets(
        cell, py_trees.trees.BehaviourTree(leaf), targets, 0.05, 1.0, on_end=ended.append
    )
    assert [run.ticks for run in result.targets] == [3, 3, 3] and result.timing is None
    assert all(run.finished and not run.fault for run in result.targets) and ended == result.targets
    assert [id(t) for t in leaf.seen] == [id(t) for t in targets for _ in range(3)]
    assert cell.advanced == 2 + 1 + 2 + 1 + 2  # two steps inside each target, one between them


class SlowStartEstimator:
    """Sleeps the given seconds per estimate (then none), on whichever thread calls it."""

    def __init__(self, durations: list[float], fails: bool = False) -> None:
        self.durations, self.fails = list(durations), fails
        self.threads: list[str] = []

    def estimate(self, frame, arms, now, target):
        self.threads.append(threading.current_thread().name)
        if self.fails:
            raise RuntimeError("no fabric")
        time.sleep(self.durations.pop(0) if self.durations else 0.0)
        return None

    def reset(self) -> None:
        pass


@pytest.mark.parametrize(
    ("durations", "runs"),
    [
        ([0.3, 0.15, 0.0], 3),  # the third run keeps the 10 Hz rate
        ([0.0], 1),  # warm already
        ([0.12] * 9, WARM_UP_RUNS),  # never in time: it gives up
    ],
)
def test_warm_up_runs_the_estimator_on_its_thread_until_it_keeps_its_rate(durations, runs):
    estimator = SlowStartEstimator(durations)
    source = ThreadedEstimates(estimator, 10.0)
    try:
        taken = source.warm_up(None, ARMS, 0.0, TARGET)
    finally:
        source.close()
    assert len(taken) == runs and estimator.threads == ["rtff-estimator"] * runs
    assert all(t >= d for t, d in zip(taken, durations, strict=False))  # measured on the thread
    assert source.update(None, ARMS, 0.0, TARGET) is None  # the warm-up leaves no estimate


def test_warm_up_stops_at_an_estimator_that_fails():
    estimator = SlowStartEstimator([], fails=True)
    source = ThreadedEstimates(estimator, 10.0)
    try:
        assert len(source.warm_up(None, ARMS, 0.0, TARGET)) == 1
    finally:
        source.close()
    assert source.errors == 1
