"""Sensor and estimator faults in simulated episodes: detection time and outcome, per fault.

Run: ``.venv/bin/python -m benchmarks.bench_faults`` (or ``python -m benchmarks faults``).
Runs the seed-6 episode (the real stack: simulated cell, expert, tree, controller) once per
fault, injected through ``cell.faults`` or ``estimator.faults``, and prints one table row each:
the detection time (sim time from the fault's start to the first tick whose ``/safety/fault`` is
set), ``ended_by`` and ``safety_fault`` of the episode result, the sim time at the end, whether a
pad still pressed at the end (ground truth), how many sent commands held a non-finite value, the
largest frame and estimate ages seen from the fault on, and the wall time of the episode.

The oracle estimator reads the simulator's mesh and never the camera's frames, so camera faults
reach its estimates only through the Safety branch's frame checks; the rows marked ``learned``
run the shipped learned estimator, which estimates from the frames. Faults begin at 2.5 s of the
oracle episode (both pads commanded to press, 1.8-3.3 s) and at 2.0 s of the learned one. An oracle
episode whose fault clears runs to its end (at most 40 s); every other one is given 4 s from the
fault's start (learned episodes are slow).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.config import RunConfig, TaskConfig
from app.watched_episode import watch_episode
from hardware.sim.cell import SimCellConfig
from hardware.sim.faults import (
    ArmNaN,
    ArmSilent,
    CameraDrop,
    CameraFreeze,
    DepthHoles,
    ForceSpike,
    SensorFaultConfig,
)
from perception.estimator import EstimatorConfig, OracleConfig
from perception.estimator_faults import EstimatorFaultConfig, EstimatorGarbage, EstimatorRaises
from perception.learned_estimator_config import LearnedEstimatorConfig

SEED = 6
ORACLE_START_S = 2.5
LEARNED_START_S = 2.0
DETECT_S = 4.0  # time a lasting fault is given
EPISODE_S = 40.0  # time an episode whose fault clears is given


@dataclass(frozen=True)
class Case:
    """One fault and how it is injected."""

    name: str
    injected: str
    cell: tuple[SensorFaultConfig, ...] = ()
    estimator: tuple[EstimatorFaultConfig, ...] = ()
    learned: bool = False

    @property
    def start_s(self) -> float:
        """When the first fault begins (without faults, when they begin in the other rows)."""
        default = LEARNED_START_S if self.learned else ORACLE_START_S
        return min((f.start_s for f in (*self.cell, *self.estimator)), default=default)

    @property
    def timeout_s(self) -> float:
        """The whole episode for an oracle fault that clears, else ``DETECT_S`` from its start."""
        clears = all(f.duration_s is not None for f in (*self.cell, *self.estimator))
        return EPISODE_S if clears and not self.learned else self.start_s + DETECT_S


def _cases() -> list[Case]:
    o, learned = ORACLE_START_S, LEARNED_START_S
    return [
        Case("no fault", ""),
        Case("no fault", "", learned=True),
        Case("camera drop", "camera_drop", (CameraDrop(o),)),
        Case("camera drop, 2 frames", "camera_drop 0.1 s", (CameraDrop(o, 0.1),)),
        Case("camera drop, 2 frames", "camera_drop 0.1 s", (CameraDrop(learned, 0.1),), (), True),
        Case("camera drop, 0.6 s", "camera_drop 0.6 s", (CameraDrop(learned, 0.6),), (), True),
        Case("frozen camera", "camera_freeze", (CameraFreeze(o),)),
        Case("depth holes (0)", "depth_holes 20 × r 12 px, 0", (DepthHoles(learned),), (), True),
        Case(
            "depth holes (NaN)",
            "depth_holes 20 × r 12 px, nan",
            (DepthHoles(learned, fill="nan"),),
            (),
            True,
        ),
        Case("NaN force", "arm_nan left force", (ArmNaN(o, side="left"),)),
        Case("NaN pose", "arm_nan right position", (ArmNaN(o, side="right", signal="position"),)),
        Case("force spike", "force_spike left +40 N 0.1 s", (ForceSpike(o, 0.1, side="left"),)),
        Case("silent arm", "arm_silent right", (ArmSilent(o, side="right"),)),
        Case("estimator raises", "raise", (), (EstimatorRaises(o),)),
        Case("estimator raises, 0.4 s", "raise 0.4 s", (), (EstimatorRaises(o, 0.4),)),
        Case("NaN estimate", "garbage nan", (), (EstimatorGarbage(o),)),
        Case(
            "nonsense estimate, 0.5 s",
            "garbage random 0.5 s",
            (),
            (EstimatorGarbage(o, 0.5, values="random"),),
        ),
    ]


@dataclass(frozen=True)
class Row:
    """What one faulty episode did."""

    detected_s: float | None
    ended_by: str
    fault: str
    end_s: float
    pressing: bool
    non_finite: int
    max_frame_age_s: float
    max_estimate_age_s: float
    estimator_errors: int
    wall_s: float


def run_case(case: Case) -> Row:
    """Run ``case``'s episode and measure it."""
    estimator: EstimatorConfig = (
        LearnedEstimatorConfig() if case.learned else OracleConfig(faults=list(case.estimator))
    )
    config = RunConfig(
        cell=SimCellConfig(faults=list(case.cell)),
        estimator=estimator,
        task=TaskConfig(seed=SEED, timeout_s=case.timeout_s),
    )
    run = watch_episode(config)
    after = run.since(case.start_s)
    non_finite = sum(
        not (
            np.all(np.isfinite(sent.as_vector()))
            and all(
                a.profile is None or np.all(np.isfinite(a.profile)) for a in (sent.left, sent.right)
            )
        )
        for sent in run.sent
    )
    return Row(
        detected_s=run.detected_after(case.start_s),
        ended_by=run.result.ended_by,
        fault=run.result.safety_fault,
        end_s=run.result.sim_time_s,
        pressing=any(run.pressing),
        non_finite=non_finite,
        max_frame_age_s=max(run.frame_ages[after]),
        max_estimate_age_s=max(run.estimate_ages[after]),
        estimator_errors=run.estimator_errors,
        wall_s=run.wall_s,
    )


def main() -> None:
    """Print one row per fault."""
    print(
        "| fault | estimator | injected at | detected after (sim s) | ended_by | safety_fault | "
        "end (sim s) | pad pressing at end | non-finite commands | max frame / estimate "
        "age (s) | estimator errors | wall (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for case in _cases():
        row = run_case(case)
        faulty = bool(case.cell or case.estimator)
        injected = f"{case.injected} @ {case.start_s:.1f} s" if faulty else "—"
        detected = "not detected" if row.detected_s is None else f"{max(row.detected_s, 0):.2f}"
        print(
            f"| {case.name} | {'learned' if case.learned else 'oracle'} | {injected} | "
            f"{detected if faulty else '—'} | {row.ended_by} | "
            f"{row.fault or '—'} | {row.end_s:.2f} | {'yes' if row.pressing else 'no'} | "
            f"{row.non_finite} | {row.max_frame_age_s:.2f} / {row.max_estimate_age_s:.2f} | "
            f"{row.estimator_errors} | {row.wall_s:.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
