"""Episodes in simulation, end to end: ``rtff run``, the evaluation harness and the expert trials.

:func:`run_task` assembles the run a :class:`~app.config.RunConfig` describes
(:func:`app.assembly.assemble`) and hands it to the runtime loop (:func:`app.runtime.run_targets`),
which brings the panel to each of the task's targets in turn. An :class:`EpisodeObserver` watches
every tick through the cell's ground truth, which only a simulated cell offers, and measures one
:class:`EpisodeResult` per target: metrics on the simulator's *true* mesh, never on the estimate.

A run is pure in its config: the same config gives the same results, bit for bit (every random
choice is seeded from ``task.seed`` and the schedule runs on sim time), so episodes can run in
worker processes. A process runs one episode at a time (the py_trees blackboard is process-wide).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import py_trees

from app.assembly import Assembly, assemble
from app.config import RunConfig
from app.config_files import encode
from app.evaluation.variants import describe
from app.recording import EpisodeRecorder, PlotThresholds, RecordingEstimator
from app.runtime import OverrunReport, TargetRun, run_targets
from app.view_tree import LiveSnapshot
from behaviors import keys
from perception.metrics import flatness, mean_alignment_error_norm, projected_iou
from perception.provenance import code_version

FAILURE_ERROR_M = 0.05
"""The method's failure rule: an episode fails when ‖ē_T‖ exceeds this, m."""
CONVERGED_ERROR_M = 0.01
CONVERGED_IOU = 0.9
"""An episode converged when ‖ē_T‖ ≤ ``CONVERGED_ERROR_M`` and IoU ≥ ``CONVERGED_IOU``."""
SUMMARY_KEYS = (
    "terminal_error_m",
    "iou",
    "failed",
    "converged",
    "sim_time_s",
    "time_to_converge_s",
    "phase_time_s",
    "phase_switches",
    "max_force_n",
    "ended_by",
    "safety_fault",
    "stalls",
    "terminal_flatness",
    "initial_error_m",
    "initial_flatness",
    "seed",
    "target",
)
"""Keys of :meth:`EpisodeResult.summary` (and of its JSON), in order."""


class NoGroundTruthError(ValueError):
    """Episode metrics need a cell with ground truth (a simulated one)."""


@dataclass(frozen=True)
class TracePoint:
    """One control tick of an episode, measured on the true mesh.

    Attributes:
        time_s: sim time of the tick, s.
        mean_error_m: true ‖ē‖, m.
        flatness: true Φ.
        phase: the phase that commanded the tick (``coarse``, ``handoff``, ``servo``, ``done``,
            ``safety``).
    """

    time_s: float
    mean_error_m: float
    flatness: float
    phase: str


@dataclass(frozen=True)
class EpisodeProgress:
    """What the progress callback gets after every tick.

    Attributes:
        point: the tick's trace point.
        estimated_error_m: ‖ē‖ of the tree's latest estimate, None before the first.
        active: name of the active leaf of ``Tasks``.
        feedback: that leaf's feedback message.
        tree_snapshot: the tree's live snapshot (:class:`app.view_tree.LiveSnapshot`) when
            ``show_tree`` is set and the tree's statuses changed this tick, else None.
    """

    point: TracePoint
    estimated_error_m: float | None
    active: str
    feedback: str
    tree_snapshot: str | None = None


@dataclass(frozen=True)
class EpisodeResult:
    """The outcome of one episode (all errors on the true mesh).

    Attributes:
        terminal_error_m: ‖ē_T‖ at the end, m.
        iou: projected IoU of the final and the target footprints.
        failed: ‖ē_T‖ > 0.05 m (the method's failure rule).
        converged: ‖ē_T‖ ≤ 0.01 m and IoU ≥ 0.9.
        sim_time_s: sim time at the end, s.
        time_to_converge_s: sim time at which the tree declared convergence (entered Done);
            for a converged episode without that declaration (the w/o VS variant, whose Done
            is its time budget, or a timeout) the end of the episode; None otherwise.
        phase_time_s: sim time commanded by each phase, s.
        phase_switches: number of changes of the commanding phase.
        max_force_n: largest measured pad force magnitude, N.
        ended_by: ``done`` (the tree finished), ``safety`` (a safety stop) or ``timeout``.
        safety_fault: the latched safety fault, '' if none.
        stalls: each time a phase gave up for lack of progress (sim time, phase, why), in order.
        terminal_flatness: true Φ at the end.
        initial_error_m: true ‖ē‖ at the start, m.
        initial_flatness: true Φ at the start.
        seed: the task's seed.
        target: (x, y, yaw) of the target used (m, m, degrees).
        trace: one point per tick.
    """

    terminal_error_m: float
    iou: float
    failed: bool
    converged: bool
    sim_time_s: float
    time_to_converge_s: float | None
    phase_time_s: dict[str, float]
    phase_switches: int
    max_force_n: float
    ended_by: str
    safety_fault: str
    stalls: tuple[str, ...]
    terminal_flatness: float
    initial_error_m: float
    initial_flatness: float
    seed: int
    target: tuple[float, float, float]
    trace: tuple[TracePoint, ...] = field(repr=False)

    def summary(self) -> dict[str, Any]:
        """The summary as plain JSON-able values, keys :data:`SUMMARY_KEYS`."""
        values = asdict(self)
        summary = {key: values[key] for key in SUMMARY_KEYS}
        summary["target"] = list(self.target)
        summary["stalls"] = list(self.stalls)
        return summary

    def trace_columns(self) -> dict[str, list]:
        """The trace as columns ``time_s``, ``mean_error_m``, ``flatness``, ``phase``."""
        names = ("time_s", "mean_error_m", "flatness", "phase")
        return {name: [getattr(point, name) for point in self.trace] for name in names}

    def to_json(self, include_trace: bool = True) -> dict[str, Any]:
        """JSON-ready dict: the summary and (with ``include_trace``) the trace under ``trace``."""
        data = self.summary()
        if include_trace:
            data["trace"] = self.trace_columns()
        return data

    def format_summary(self) -> str:
        """A human-readable summary, one quantity per line."""
        converge = (
            "never" if self.time_to_converge_s is None else f"{self.time_to_converge_s:.2f} s"
        )
        phases = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in self.phase_time_s.items())
        x, y, yaw = self.target
        lines = [
            f"target          x={x:.3f} m, y={y:.3f} m, yaw={yaw:.1f}°",
            f"ended by        {self.ended_by}"
            + (f" ({self.safety_fault})" if self.safety_fault else ""),
            f"terminal ‖ē_T‖  {self.terminal_error_m * 1e3:.1f} mm "
            f"(start {self.initial_error_m * 1e3:.1f} mm)",
            f"IoU             {self.iou:.3f}",
            f"flatness Φ      {self.terminal_flatness:.3f} (start {self.initial_flatness:.3f})",
            f"converged       {'yes' if self.converged else 'no'} "
            f"(‖ē_T‖ ≤ {CONVERGED_ERROR_M} m and IoU ≥ {CONVERGED_IOU})",
            f"failed          {'yes' if self.failed else 'no'} (‖ē_T‖ > {FAILURE_ERROR_M} m)",
            f"sim time        {self.sim_time_s:.2f} s",
            f"time to Done    {converge}",
            f"phase time      {phases}",
            f"phase switches  {self.phase_switches}",
            f"max pad force   {self.max_force_n:.1f} N",
        ]
        if self.ended_by == "timeout" and self.trace:
            lines.insert(2, f"timed out in    the {self.trace[-1].phase} phase")
        lines += [f"stalled         {stall}" for stall in self.stalls]
        return "\n".join(lines)


ProgressCallback = Callable[[EpisodeProgress], None]


class EpisodeObserver:
    """Measures every tick of a run on the cell's ground truth, one :class:`EpisodeResult` a target.

    Args:
        run: the assembled run (its cell must offer ground truth).
        progress: called after every tick with an :class:`EpisodeProgress`.
        show_tree: pass the tree's live snapshot to ``progress`` on every status change.
        recorder: the rerun recording to log every tick to, or None.

    Raises:
        NoGroundTruthError: the cell has no ground truth.
    """

    def __init__(
        self,
        run: Assembly,
        progress: ProgressCallback | None = None,
        show_tree: bool = False,
        recorder: EpisodeRecorder | None = None,
    ) -> None:
        if run.cell.observer is None:
            raise NoGroundTruthError(
                "episode metrics need a cell with ground truth (cell.type sim)"
            )
        self.run = run
        self.truth = run.cell.observer
        self.progress = progress
        self.show_tree = show_tree
        self.recorder = recorder
        self.root = run.tree.root
        self.tasks = next(node for node in self.root.iterate() if node.name == "Tasks")
        self.reader = py_trees.blackboard.Client(name="episode observer")
        keys.register(self.reader, reads=keys.ALL_KEYS)
        self.results: list[EpisodeResult] = []
        self._index = -1
        self._statuses: tuple[str, ...] = ()
        self.live_tree = LiveSnapshot(run.tree)

    def on_tick(self, index: int) -> None:
        """Measure the tick just run for target ``index``."""
        if index != self._index:
            self._begin(index)
        now = self.run.cell.now()
        vertices, error, flat = self._true_state()
        phase = self._read(keys.PHASE)
        if self._trace and phase != self._trace[-1].phase:
            self._switches += 1
        if phase == "done" and self._converged_at is None and self.run.config.tree.visual_servo:
            self._converged_at = now
        self._trace.append(TracePoint(now, error, flat, phase))
        self._phase_ticks[phase] = self._phase_ticks.get(phase, 0) + 1
        arms = self._read(keys.ARMS)
        self._max_force = max(
            self._max_force, *(float(np.linalg.norm(a.force)) for a in (arms.left, arms.right))
        )
        estimate = self._read(keys.ESTIMATE)
        estimated = None if estimate is None else estimate.mean_error_norm
        tip = self.tasks.tip()
        active, feedback = (tip.name, tip.feedback_message) if tip is not None else ("", "")
        snapshot = None
        if self.recorder is not None or self.show_tree:
            snapshot = self.live_tree.text()
        if self.recorder is not None:
            self.recorder.log_tick(
                now,
                self._read(keys.FRAME),
                None if estimate is None else estimate.vertices,
                vertices,
                self.truth.pad_poses()[:, :3],
                arms,
                phase,
                f"{active}: {feedback}\n\n{snapshot}",
                estimated,
                error,
                flat,
            )
        if self.progress is not None:
            changed = self.show_tree and self._tree_statuses() != self._statuses
            if changed:
                self._statuses = self._tree_statuses()
            self.progress(
                EpisodeProgress(
                    self._trace[-1], estimated, active, feedback, snapshot if changed else None
                )
            )

    def finish(self, outcome: TargetRun) -> EpisodeResult:
        """Measure the end of the target that just ended, as the runtime reports it."""
        run, index = self.run, outcome.index
        finished, fault = outcome.finished, outcome.fault
        vertices, terminal_error, terminal_flatness = self._true_state()
        target = self._target
        iou = projected_iou(vertices, target, run.template.faces)
        converged = terminal_error <= CONVERGED_ERROR_M and iou >= CONVERGED_IOU
        now = run.cell.now()
        converged_at = self._converged_at
        if converged_at is None and converged:
            converged_at = now
        period = run.config.control_period_s
        result = EpisodeResult(
            terminal_error_m=terminal_error,
            iou=iou,
            failed=terminal_error > FAILURE_ERROR_M,
            converged=converged,
            sim_time_s=now,
            time_to_converge_s=converged_at,
            phase_time_s={p: round(n * period, 9) for p, n in self._phase_ticks.items()},
            phase_switches=self._switches,
            max_force_n=self._max_force,
            ended_by=("safety" if fault else "done") if finished else "timeout",
            safety_fault=fault,
            stalls=tuple(self._read(keys.STALLS) or ())[self._stalls_before :],
            terminal_flatness=terminal_flatness,
            initial_error_m=self._initial_error,
            initial_flatness=self._initial_flatness,
            seed=int(run.config.task.seed),
            target=run.targets[index].as_tuple(),
            trace=tuple(self._trace),
        )
        self.results.append(result)
        return result

    def _begin(self, index: int) -> None:
        self._index = index
        self._target = self.run.target_meshes[index]
        _, self._initial_error, self._initial_flatness = self._true_state()
        self._trace: list[TracePoint] = []
        self._phase_ticks: dict[str, int] = {}
        self._switches, self._max_force, self._converged_at = 0, 0.0, None
        self._stalls_before = len(self._read(keys.STALLS) or ())

    def _read(self, key: keys.Key) -> Any:
        return keys.read(self.reader, key)

    def _true_state(self) -> tuple[np.ndarray, float, float]:
        vertices = self.truth.vertices()
        return vertices, mean_alignment_error_norm(vertices, self._target), flatness(vertices)

    def _tree_statuses(self) -> tuple[str, ...]:
        return tuple(f"{node.name}:{node.status.value}" for node in self.root.iterate())


@dataclass(frozen=True)
class TaskResult:
    """The outcome of a task.

    Attributes:
        episodes: one result per target reached or tried, in order.
        timing: how the control loop held its period on the wall clock (real-time cells only).
        cell: what the cell measured of itself (a CAN cell's link: latency, bus load, faults).
    """

    episodes: list[EpisodeResult]
    timing: OverrunReport | None = None
    cell: dict[str, Any] = field(default_factory=dict)


def recording_name(config: RunConfig) -> str:
    """The recording's name in the viewer: ``rtff seed 0, Full (learned estimator)``."""
    return f"rtff seed {config.task.seed}, {describe(config)}"


def recording_properties(config: RunConfig) -> dict[str, str]:
    """What made a run, for its recording: seed, variant, estimator, coarse policy, panel, code."""
    code = code_version()
    return {
        "seed": str(config.task.seed),
        "variant": describe(config),
        "estimator": config.estimator.get_choice_name(type(config.estimator)),
        "coarse_policy": config.coarse.get_choice_name(type(config.coarse)),
        "panel": str(config.panel.template or "shipped T-shirt front panel"),
        "rtff_version": str(code["version"] or "unknown"),
        "commit": (code["commit"] or "not a git checkout") + (" (dirty)" if code["dirty"] else ""),
    }


def plot_thresholds(config: RunConfig) -> PlotThresholds:
    """The thresholds a recording draws: the tree's handoff and grasp, the protocol's bound."""
    thresholds = config.tree.thresholds
    return PlotThresholds(
        handoff_error_m=thresholds.alignment_m.enter,
        converged_error_m=CONVERGED_ERROR_M,
        handoff_flatness=thresholds.flatness.enter,
        grasp_force_n=thresholds.grasp_force_n.enter,
    )


def run_task(
    config: RunConfig, progress: ProgressCallback | None = None, show_tree: bool = False
) -> TaskResult:
    """Run the config's task in simulation: one :class:`EpisodeResult` per target reached or tried.

    A safety stop ends the task; the targets after it are not tried.

    Args:
        config: the resolved run config (``cell.type`` must offer ground truth).
        progress: called after every tick with an :class:`EpisodeProgress`.
        show_tree: pass the tree's live snapshot to ``progress`` on every status change.

    Raises:
        ValueError: the config cannot be built (e.g. a target off the camera's view).
    """
    run = assemble(config)
    recorder = None
    try:
        if config.recording.path is not None or config.recording.viewer is not None:
            recorder = EpisodeRecorder(
                config.recording,
                run.template.faces,
                run.target_meshes[0],
                name=recording_name(config),
                properties=recording_properties(config),
                thresholds=plot_thresholds(config),
            )
            recorder.log_config(encode(config))
            if config.recording.frames:
                recorder.log_estimator_context(run.cell.pad_radius_m, config.task.seed)
                # both estimate sources call their ``estimator``: record what it is given
                run.estimates.estimator = RecordingEstimator(run.estimates.estimator, recorder)
        observer = EpisodeObserver(run, progress, show_tree, recorder)
        runtime = run_targets(
            run.cell,
            run.tree,
            run.target_meshes,
            config.control_period_s,
            config.task.timeout_s,
            on_tick=observer.on_tick,
            on_end=observer.finish,
        )
        return TaskResult(observer.results, runtime.timing, run.cell.report())
    finally:
        try:
            run.close()  # stops the estimator's thread first: it logs its calls to the recording
        finally:
            if recorder is not None:
                recorder.close()


def run_episode(config: RunConfig, progress: ProgressCallback | None = None) -> EpisodeResult:
    """Run a single-target task (:func:`run_task`) and return its one result.

    Raises:
        ValueError: the task has more than one target, or the config cannot be built.
    """
    if len(config.task.targets) > 1:
        raise ValueError("run_episode runs one target; use run_task for a list of targets")
    return run_task(config, progress).episodes[0]
