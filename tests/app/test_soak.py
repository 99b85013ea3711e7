"""Soak: 100 short episodes in one process, some with faults, leak neither memory nor files."""

from __future__ import annotations

import gc
import os
import threading
import time

import numpy as np
import pytest

from app.config import RunConfig, TaskConfig
from app.run_episode import run_episode
from hardware.sim.cell import SimCellConfig
from hardware.sim.faults import ArmNaN, ArmSilent, CameraFreeze, ForceSpike
from perception.estimator import OracleConfig
from perception.estimator_faults import EstimatorGarbage, EstimatorRaises

EPISODES = 100
WARM_UP = 10
TIMEOUT_S = 1.5
MAX_RSS_GROWTH_MB = 30.0
"""Resident memory may grow by at most this much from the end of the warm-up to the end."""
FAULTS = [  # (cell faults, estimator faults, the fault the episode must stop with)
    ([ForceSpike(start_s=0.3, duration_s=0.1)], [], "left pad force 40.0 N over 20.0 N"),
    ([ArmNaN(start_s=0.2, side="right", signal="position")], [], "non-finite right arm state"),
    ([ArmSilent(start_s=0.2)], [], "left arm state 0.25 s old (limit 0.25 s)"),
    ([CameraFreeze(start_s=0.1)], [], "camera image unchanged for 1.00 s (limit 1.0 s)"),
    ([], [EstimatorGarbage(start_s=0.3)], "non-finite fabric estimate"),
    ([], [EstimatorRaises(start_s=0.2)], "fabric estimate 1.00 s old (limit 1.0 s)"),
]


def resident_mb() -> float:
    """This process's resident memory (VmRSS), MB."""
    with open("/proc/self/status") as status:
        line = next(line for line in status if line.startswith("VmRSS:"))
    return int(line.split()[1]) / 1024.0


def open_files() -> int:
    """This process's open file descriptors."""
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs Linux's /proc")
def test_a_hundred_episodes_in_one_process_end_with_results_and_leak_nothing():
    seeds = np.random.default_rng(2026).integers(0, 10_000, EPISODES)
    started = time.perf_counter()
    results, expected, samples = [], [], []
    for k, seed in enumerate(seeds):
        cell_faults, estimator_faults, fault = (
            FAULTS[k // 3 % len(FAULTS)] if k % 3 == 2 else ([], [], "")
        )
        config = RunConfig(
            cell=SimCellConfig(faults=cell_faults),
            estimator=OracleConfig(faults=estimator_faults),
            task=TaskConfig(seed=int(seed), timeout_s=TIMEOUT_S),
        )
        results.append(run_episode(config))
        expected.append(fault)
        gc.collect()
        samples.append((resident_mb(), open_files(), threading.active_count()))
    wall = time.perf_counter() - started
    rss = [s[0] for s in samples]
    files = [s[1] for s in samples]
    print(
        f"\nsoak: {EPISODES} episodes in {wall:.0f} s; RSS {rss[0]:.0f} MB after the first, "
        f"{rss[WARM_UP - 1]:.0f} MB after the warm-up ({WARM_UP}), {rss[-1]:.0f} MB at the end "
        f"(max {max(rss[WARM_UP - 1 :]):.0f}); open files {files[0]}, {files[WARM_UP - 1]}, "
        f"{files[-1]} (max {max(files)}); threads {samples[-1][2]}"
    )
    assert len(results) == EPISODES
    for result, fault, seed in zip(results, expected, seeds, strict=True):
        if fault:
            assert (result.ended_by, result.safety_fault) == ("safety", fault), seed
        else:
            assert result.ended_by == "timeout" and result.safety_fault == "", seed
        assert result.sim_time_s <= TIMEOUT_S + 1e-9 and len(result.trace) >= 1
    assert max(rss[WARM_UP - 1 :]) - rss[WARM_UP - 1] <= MAX_RSS_GROWTH_MB
    assert max(files[WARM_UP - 1 :]) <= files[WARM_UP - 1]
    assert samples[-1][2] == samples[WARM_UP - 1][2]  # no thread left behind
