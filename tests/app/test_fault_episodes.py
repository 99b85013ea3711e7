"""Sensor and estimator faults in simulated episodes: detected in time, stopped safely, reported.

Each episode runs the real stack (simulated cell, oracle estimator, expert, tree) as
:func:`app.run_episode.run_task` does, with a fault injected through the config; the seed-6
episode's pads hover until about 3.4 s and press from there to 4.4 s. Detection times are sim
time from the fault's start to the first tick whose ``/safety/fault`` is set.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.cli import main
from app.config import RunConfig, TaskConfig
from app.runtime import SimTimeEstimates
from app.watched_episode import WatchedEpisode, watch_episode
from behaviors.config import SafetyConfig
from hardware.interfaces import ArmState, DualArmState
from hardware.sim.cell import SimCellConfig
from hardware.sim.faults import ArmNaN, ArmSilent, CameraDrop, CameraFreeze, ForceSpike
from perception.estimator import FabricEstimate, OracleConfig
from perception.estimator_faults import EstimatorGarbage, EstimatorRaises, InjectedEstimatorError

SEED = 6
PERIOD = RunConfig().control_period_s
ESTIMATE_PERIOD = 1.0 / RunConfig().estimator_rate_hz
LIMITS = SafetyConfig()
START = 0.5  # s: the pads hover
PRESSED_FOR_S = 0.3  # how long both pads have been commanded to press at the faults' start


def run_with(cell_faults=(), estimator_faults=(), timeout_s: float = 3.0) -> WatchedEpisode:
    """The seed-6 episode with these faults, as ``run_task`` runs it, watched every tick."""
    return watch_episode(
        RunConfig(
            cell=SimCellConfig(faults=list(cell_faults)),
            estimator=OracleConfig(faults=list(estimator_faults)),
            task=TaskConfig(seed=SEED, timeout_s=timeout_s),
        )
    )


def assert_stopped_safely(run: WatchedEpisode, fault: str) -> None:
    """Ended by the safety stop with ``fault``: every command finite, lifting and slowing down
    from the stop on, neither pad pressing at the end (ground truth)."""
    assert run.result.ended_by == "safety" and run.result.safety_fault == fault
    assert run.faults[-1] == fault
    for command in run.sent:
        assert np.all(np.isfinite(command.as_vector()))
        for arm in (command.left, command.right):
            assert arm.profile is None or np.all(np.isfinite(arm.profile))
    stop = run.faults.index(fault)
    speeds = []
    for command in run.sent[stop:]:
        assert command.left.fz == command.right.fz == 0.0  # lifting
        speeds.append(np.abs(command.as_vector()[[0, 1, 2, 4, 5, 6]]))
    assert np.all(np.diff(speeds, axis=0) <= 1e-12)  # braking within the filter's limits
    assert run.pressing == (False, False)


CASES = {
    # fault: (cell faults, estimator faults, reason, documented bound on the detection time)
    "camera_drop": (
        [CameraDrop(start_s=START)],
        [],
        "camera frame 1.05 s old (limit 1.0 s)",
        LIMITS.max_frame_age_s + PERIOD,
    ),
    "camera_freeze": (
        [CameraFreeze(start_s=START)],
        [],
        "camera image unchanged for 1.05 s (limit 1.0 s)",
        LIMITS.max_frozen_frame_s + PERIOD,
    ),
    "arm_nan (position)": (
        [ArmNaN(start_s=START, side="right", signal="position")],
        [],
        "non-finite right arm state",
        PERIOD,
    ),
    "arm_silent": (
        [ArmSilent(start_s=START, side="left")],
        [],
        "left arm state 0.30 s old (limit 0.25 s)",
        LIMITS.max_arm_age_s + PERIOD,
    ),
    "estimator garbage (nan)": (
        [],
        [EstimatorGarbage(start_s=START, values="nan")],
        "non-finite fabric estimate",
        ESTIMATE_PERIOD,
    ),
}


@pytest.mark.parametrize("name", CASES)
def test_a_fault_is_detected_in_time_and_ends_in_a_safe_stop(name):
    cell_faults, estimator_faults, reason, bound = CASES[name]
    run = run_with(cell_faults, estimator_faults, timeout_s=START + bound + 1.0)
    detected = run.detected_after(START)
    assert detected is not None and -1e-9 <= detected <= bound + 1e-9
    assert_stopped_safely(run, reason)


def test_an_estimator_that_raises_is_survived_as_a_lost_estimate():
    run = run_with(estimator_faults=[EstimatorRaises(start_s=START)], timeout_s=3.0)
    detected = run.detected_after(START)
    bound = LIMITS.max_estimate_age_s + ESTIMATE_PERIOD + PERIOD
    assert detected is not None and -1e-9 <= detected <= bound + 1e-9
    assert_stopped_safely(run, "fabric estimate 1.05 s old (limit 1.0 s)")
    assert isinstance(run.last_estimator_error, InjectedEstimatorError)


@pytest.fixture(scope="module")
def pressing_s() -> float:
    """A time at which both pads of the fault-free seed-6 episode have pressed for a while, s."""
    run = run_with(timeout_s=10.0)
    ticks = round(PRESSED_FOR_S / PERIOD)
    both = [sent.left.fz > 0 and sent.right.fz > 0 for sent in run.sent]
    start = next(k for k in range(len(both) - ticks) if all(both[k : k + ticks + 1]))
    return run.times[start + ticks]


def test_a_force_spike_while_pressing_stops_and_lifts_both_pads(pressing_s):
    spike = ForceSpike(start_s=pressing_s, duration_s=0.1, side="left", force_n=40.0)
    run = run_with([spike], timeout_s=pressing_s + 1.5)
    pressing_before = run.sent[run.tick_at(pressing_s) - 1]
    assert pressing_before.left.fz > 0 and pressing_before.right.fz > 0
    assert run.detected_after(pressing_s) == pytest.approx(0.0, abs=1e-9)
    assert run.faults[run.tick_at(pressing_s)].startswith("left pad force 4")
    assert_stopped_safely(run, run.faults[-1])
    assert run.result.sim_time_s < pressing_s + LIMITS.lift_timeout_s  # lift confirmed


@pytest.mark.slow
def test_nan_in_a_pressing_arms_force_lifts_the_pads_and_gives_up_confirming_after_the_timeout(
    pressing_s,
):
    run = run_with([ArmNaN(start_s=pressing_s, side="left")], timeout_s=pressing_s + 3.0)
    assert run.detected_after(pressing_s) == pytest.approx(0.0, abs=1e-9)
    assert_stopped_safely(run, "non-finite left arm state")
    end = pressing_s + LIMITS.lift_timeout_s  # a NaN F_z never confirms the lift
    assert run.result.sim_time_s == pytest.approx(end, abs=PERIOD + 1e-9)


def test_faults_that_clear_quickly_do_not_stop_the_episode():
    drop = CameraDrop(start_s=START, duration_s=2 * PERIOD)  # two frames dropped
    outage = EstimatorRaises(start_s=1.0, duration_s=0.4)  # four estimates lost, 0.9 s kept
    run = run_with([drop], [outage], timeout_s=2.0)
    assert run.result.ended_by == "timeout" and run.result.safety_fault == ""
    assert not any(run.faults)
    assert max(run.frame_ages) == pytest.approx(2 * PERIOD)
    assert max(run.estimate_ages) == pytest.approx(1.35 - 0.9)  # seen by the age guards
    assert run.frame_ages[-1] == 0.0 and run.estimate_ages[-1] < ESTIMATE_PERIOD


def test_a_finite_nonsense_estimate_is_not_a_safety_fault():
    garbage = EstimatorGarbage(start_s=START, duration_s=0.3, values="random")
    run = run_with(estimator_faults=[garbage], timeout_s=1.5)
    assert run.result.ended_by == "timeout" and not any(run.faults)
    for command in run.sent:
        assert np.all(np.isfinite(command.as_vector()))


def test_rtff_run_takes_faults_from_the_config_and_reports_the_stop(tmp_path, capsys):
    path = tmp_path / "run.json"
    spike = f"{{type: force_spike, start_s: {START}, duration_s: 0.1, side: right, force_n: 30}}"
    argv = ["run", "--seed", str(SEED), "--estimator", "oracle", "--timeout", "2", "--no-record"]
    assert main([*argv, "--set", f"cell.faults=[{spike}]", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "ended by        safety (right pad force 30.0 N over 20.0 N)" in out
    assert "variant         Full (oracle estimator)" in out
    result = json.loads(path.read_text())
    assert result["ended_by"] == "safety"
    assert result["safety_fault"] == "right pad force 30.0 N over 20.0 N"
    assert math.isclose(result["sim_time_s"], START + 0.1, abs_tol=1e-9)  # lifted as it clears
    assert result["config"]["cell"]["faults"] == [
        {
            "type": "force_spike",
            "start_s": START,
            "duration_s": 0.1,
            "side": "right",
            "force_n": 30.0,
        }
    ]


@pytest.mark.parametrize(
    ("override", "message"),
    [
        (
            "cell.faults=[{type: camera_drop, start_s: 1}, {type: arm_nan, side: middle}]",
            "cell.faults[1]: side must be one of left, right, got 'middle'",
        ),
        (
            "cell.faults=[{type: camera_dorp}]",
            "cell.faults[0].type: unknown kind 'camera_dorp'; known: arm_nan, arm_silent, "
            "camera_drop, camera_freeze, depth_holes, force_spike",
        ),
        (
            "cell.faults=[{type: force_spike, force: 30}]",
            "cell.faults[0].force: unknown key; cell.faults[0] has duration_s, force_n, side, "
            "start_s",
        ),
        (
            "estimator.faults=[{type: raise, duration_s: 0}]",
            "estimator.faults[0]: duration_s must be finite and > 0 (or null), got 0.0",
        ),
        (
            "estimator.faults=[{type: garbage, values: zeros}]",
            "estimator.faults[0]: values must be 'nan' or 'random', got 'zeros'",
        ),
    ],
)
def test_a_bad_fault_is_refused_in_one_line_naming_its_entry(override, message, capsys):
    assert main(["config", "show", "--set", "estimator.type=oracle", "--set", override]) == 2
    assert capsys.readouterr().err == f"rtff: error: {message}\n"


class Flaky:
    """An estimator that raises on the calls whose index is in ``failing``."""

    def __init__(self, failing: set[int]) -> None:
        self.failing = failing
        self.calls = 0

    def reset(self) -> None:
        pass

    def estimate(self, frame, arms, time, target):
        self.calls += 1
        if self.calls - 1 in self.failing:
            raise RuntimeError("model crashed")
        return FabricEstimate.from_vertices(target, target, time)


def test_sim_time_estimates_count_an_estimator_that_raises_and_keep_the_last_estimate():
    target = np.zeros((4, 3))
    arms = DualArmState(ArmState(np.zeros(3)), ArmState(np.zeros(3)))
    source = SimTimeEstimates(Flaky(failing={1, 2}), rate_hz=10.0)
    source.reset()
    stamps = [source.update(None, arms, round(k * 0.1, 9), target).timestamp for k in range(4)]
    assert stamps == pytest.approx([0.0, 0.0, 0.0, 0.3])
    assert source.errors == 2 and str(source.last_error) == "model crashed"
