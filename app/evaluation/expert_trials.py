"""The method's evaluation protocol for the scripted expert alone (issue 5's acceptance run).

The protocol's trials (:mod:`app.task`: the neckline at 0°, 90°, 180° and 270°, each with five
random wrinkle seeds, paired with twenty pre-sampled flat targets in the camera's view) run the
coarse phase of the tree alone on the runtime loop (the "w/o VS" tree: Safety ▸ Done after
``max_time_s`` ▸ CoarsePhase), with the oracle estimate at every tick::

    arms -> oracle estimate -> expert.act -> DualArmController (with the grasp span) -> arms

An observer records when the tree's handoff condition (``tree.thresholds``: Φ ≥ ε_Φ and ‖ē‖ ≤
ε_ē, their *enter* thresholds) first holds on the true mesh, and stops the trial there. The expert
sees only the observation; the true mesh reaches it through the oracle estimator, as in the
method's oracle experiments.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from app.assembly import assemble
from app.config import RunConfig, TargetConfig
from app.runtime import run_targets
from app.task import Trial, protocol_trials, sample_targets
from behaviors.config import GuardThresholds
from perception.estimator import OracleConfig
from perception.metrics import flatness, mean_alignment_error_norm, planar_pose_error


@dataclass(frozen=True)
class TrialResult:
    """What one trial reached.

    Attributes:
        trial: the protocol trial.
        initial_flatness: ``Φ`` of the initial state.
        initial_error: ``‖ē‖`` of the initial state, m.
        handoff_time: sim time at which the handoff condition first held, s (None: never).
        flatness: ``Φ`` at handoff (or at the time limit).
        error: ``‖ē‖`` at handoff (or at the time limit), m.
        angle_error: ``|θ|`` at handoff (or at the time limit), rad.
        primitives: labels of the primitives the expert started.
    """

    trial: Trial
    initial_flatness: float
    initial_error: float
    handoff_time: float | None
    flatness: float
    error: float
    angle_error: float
    primitives: tuple[str, ...] = field(default=())

    @property
    def success(self) -> bool:
        """Whether the handoff condition was reached in time."""
        return self.handoff_time is not None


def coarse_only(config: RunConfig, max_time_s: float) -> RunConfig:
    """``config`` as the expert trials run it: oracle at every tick, coarse phase only."""
    return replace(
        config,
        estimator=OracleConfig(),
        estimator_rate_hz=config.control_rate_hz,
        tree=replace(config.tree, visual_servo=False, coarse_only_duration_s=max_time_s),
        task=replace(config.task, timeout_s=max_time_s),
        recording=replace(config.recording, path=None),
    )


def handoff_reached(vertices: np.ndarray, target: np.ndarray, thresholds: GuardThresholds) -> bool:
    """Whether the panel is flat and roughly aligned enough to enter the tree's handoff."""
    return (
        flatness(vertices) >= thresholds.flatness.enter
        and mean_alignment_error_norm(vertices, target) <= thresholds.alignment_m.enter
    )


def run_trial(config: RunConfig, trial: Trial) -> TrialResult:
    """Run one trial on the runtime loop until the handoff condition holds or time runs out."""
    pose = trial.target
    config = replace(
        config,
        task=replace(
            config.task,
            seed=trial.wrinkle_seed,
            orientation_deg=trial.neckline_deg,
            targets=[TargetConfig(pose.x, pose.y, pose.yaw_deg)],
        ),
    )
    run = assemble(config)
    truth, target = run.cell.observer, run.target_meshes[0]
    thresholds = config.tree.thresholds
    start = truth.vertices()
    primitives: list[str] = []
    handoff_times: list[float] = []
    script = [None]

    def handoff() -> bool:
        if handoff_reached(truth.vertices(), target, thresholds):
            handoff_times.append(run.cell.now())
            return True
        return False

    def note_primitive(_: int) -> None:
        current = getattr(run.coarse, "script", None)
        if current is not None and current is not script[0]:
            primitives.append(f"{run.cell.now() - config.control_period_s:.1f}s {current.label}")
        script[0] = current

    try:
        run_targets(
            run.cell,
            run.tree,
            run.target_meshes,
            config.control_period_s,
            config.task.timeout_s,
            on_tick=note_primitive,
            until=handoff,
        )
    finally:
        run.close()
    end = truth.vertices()
    return TrialResult(
        trial=trial,
        initial_flatness=flatness(start),
        initial_error=mean_alignment_error_norm(start, target),
        handoff_time=handoff_times[0] if handoff_times else None,
        flatness=flatness(end),
        error=mean_alignment_error_norm(end, target),
        angle_error=abs(planar_pose_error(end, target).theta),
        primitives=tuple(primitives),
    )


def run_protocol(
    config: RunConfig,
    max_time_s: float = 90.0,
    target_seed: int = 0,
    only: list[int] | None = None,
    progress: Callable[[TrialResult], None] | None = None,
) -> list[TrialResult]:
    """Run the protocol's 20 trials (or those listed in ``only``).

    Args:
        config: the run config (its panel, cell, expert, thresholds and controller are used).
        max_time_s: sim time a trial may take, s.
        target_seed: seed of the pre-sampled targets.
        only: indices of the trials to run (default: all).
        progress: called with each result as it finishes.
    """
    template = config.panel.load()
    targets = sample_targets(template, 20, target_seed, config.view, config.task.target_margin_m)
    config = coarse_only(config, max_time_s)
    results = []
    for trial in protocol_trials(targets):
        if only is not None and trial.index not in only:
            continue
        result = run_trial(config, trial)
        results.append(result)
        if progress is not None:
            progress(result)
    return results


def format_row(result: TrialResult) -> str:
    """One table row."""
    t = result.trial
    time = f"{result.handoff_time:6.1f}" if result.success else "    --"
    return (
        f"{t.index:>2}  {t.neckline_deg:>4.0f}  {t.wrinkle_seed:>4}  "
        f"{t.target.x:+.2f} {t.target.y:+.2f} {t.target.yaw_deg:+5.0f}  "
        f"{result.initial_flatness:.2f} {100 * result.initial_error:5.1f}  {time}  "
        f"{result.flatness:.3f} {100 * result.error:5.1f} {np.degrees(result.angle_error):5.1f}  "
        f"{len(result.primitives):>3}"
    )


TABLE_HEADER = " #  neck  seed  target x,y,yaw(deg)  Φ0  ē0cm  handoff_s  Φ     ēcm   θdeg  prims"


def format_summary(results: list[TrialResult], config: RunConfig, max_time_s: float) -> str:
    """Success count and median time to handoff."""
    times = [r.handoff_time for r in results if r.handoff_time is not None]
    median = f"{statistics.median(times):.1f} s" if times else "--"
    th = config.tree.thresholds
    return (
        f"handoff (Φ ≥ {th.flatness.enter}, ‖ē‖ ≤ {th.alignment_m.enter} m) within "
        f"{max_time_s:.0f} s: {len(times)}/{len(results)}; "
        f"median time to handoff {median}"
    )
