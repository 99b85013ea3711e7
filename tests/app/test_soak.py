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
MAX_RSS_GROWTH_MB = 20.0
"""The floor of resident memory (the least of ten samples) over the last ten episodes may be at
most this much above its floor over the ten episodes after the warm-up. A leak raises the floor;
the allocator's transients do not (in a process that had loaded the learned estimator before, RSS
swung between 1104 and 1151 MB from one episode to the next, back to 1104 every few episodes),
nor do the warm-up's caches (alone, RSS rose from 311 MB during the warm-up to 345 MB after it
and stayed there: 346 MB after the hundredth episode)."""
MAX_RSS_PEAK_MB = 100.0
"""No sample after the warm-up may be more than this above the warm-up's floor."""
FAULTS = [  # (cell faults, estimator faults, how the fault the episode stops with begins)
    ([ForceSpike(start_s=0.3, duration_s=0.1)], [], "left pad force "),
    ([ArmNaN(start_s=0.2, side="right", signal="position")], [], "non-finite right arm state"),
    ([ArmSilent(start_s=0.2)], [], "left arm state "),
    ([CameraFreeze(start_s=0.1)], [], "camera image unchanged for "),
    ([], [EstimatorGarbage(start_s=0.3)], "non-finite fabric estimate"),
    ([], [EstimatorRaises(start_s=0.2)], "fabric estimate "),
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
    rss = np.array([s[0] for s in samples])
    files = [s[1] for s in samples]
    warm, settled = float(rss[:WARM_UP].min()), float(rss[WARM_UP : WARM_UP + 10].min())
    end = float(rss[-10:].min())
    print(
        f"\nsoak: {EPISODES} episodes in {wall:.0f} s; RSS (MB) {rss[0]:.0f} after the first, "
        f"at least {warm:.0f} over the warm-up ({WARM_UP}), {settled:.0f} over the ten after it, "
        f"{end:.0f} over the last ten, "
        f"max {rss[WARM_UP:].max():.0f} after the warm-up; every tenth: "
        f"{' '.join(f'{v:.0f}' for v in rss[9::10])}; open files {files[0]} after the first, "
        f"{files[WARM_UP - 1]} after the warm-up, {max(files)} at most, {files[-1]} at the end; "
        f"threads {samples[-1][2]}"
    )
    assert len(results) == EPISODES
    for result, fault, seed in zip(results, expected, seeds, strict=True):
        if fault:
            assert result.ended_by == "safety", seed
            assert result.safety_fault.startswith(fault), (seed, result.safety_fault)
        else:
            assert (result.ended_by, result.safety_fault) == ("timeout", ""), seed
        assert result.sim_time_s <= TIMEOUT_S + 1e-9 and len(result.trace) >= 1
    assert end - settled <= MAX_RSS_GROWTH_MB
    assert rss[WARM_UP:].max() - warm <= MAX_RSS_PEAK_MB
    assert max(files[WARM_UP - 1 :]) <= files[WARM_UP - 1]
    assert samples[-1][2] == samples[WARM_UP - 1][2]  # no thread left behind
