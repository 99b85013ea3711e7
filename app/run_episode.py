"""Episodes end to end: ``rtff run``, the evaluation harness and the expert trials.

:func:`run_task` assembles the run a :class:`~app.config.RunConfig` describes
(:func:`app.assembly.assemble`) and hands it to the runtime loop (:func:`app.runtime.run_targets`),
which brings the panel to each of the task's targets in turn. On a cell with ground truth (a
simulated one) an :class:`EpisodeObserver` watches every tick through it and measures one
:class:`EpisodeResult` per target: metrics on the simulator's *true* mesh, never on the estimate.
A real cell has no ground truth: there an :class:`EstimateObserver` measures what the tree itself
sees, its latest estimate on the blackboard, and one :class:`EstimatedEpisodeResult` per target
says so (``measured_on: estimate``). The protocol's metrics (:func:`run_episode`, ``rtff
evaluate``) need the true mesh and refuse a cell without it.

A run is pure in its config: the same config gives the same results, bit for bit (every random
choice is seeded from ``task.seed`` and the schedule runs on sim time), so episodes can run in
worker processes. A process runs one episode at a time (the py_trees blackboard is process-wide).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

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
from behaviors.actions.confirm_placement import PlacementCheck
from hardware.interfaces import DualArmState
from perception.estimator import FabricEstimate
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
    "placements",
    "terminal_flatness",
    "initial_error_m",
    "initial_flatness",
    "seed",
    "target",
)
"""Keys of :meth:`EpisodeResult.summary` (and of its JSON), in order."""
ESTIMATED_SUMMARY_KEYS = (
    "measured_on",
    "terminal_error_m",
    "terminal_flatness",
    "estimate_age_s",
    "estimates_seen",
    "converged",
    "time_s",
    "time_to_converge_s",
    "phase_time_s",
    "phase_switches",
    "max_force_n",
    "ended_by",
    "safety_fault",
    "stalls",
    "placements",
    "initial_error_m",
    "initial_flatness",
    "seed",
    "target",
)
"""Keys of :meth:`EstimatedEpisodeResult.summary` (and of its JSON), in order."""
NO_GROUND_TRUTH = "no ground truth on this cell"
NEEDS_TRUTH = (
    "metrics on the true mesh (rtff evaluate, the protocol's trials) need a cell with ground "
    "truth (cell.type sim or can-emulated); on a real cell, rtff run reports the tree's estimate"
)
"""Why a cell without ground truth is refused where the true mesh is needed (one line)."""


class NoGroundTruthError(ValueError):
    """Metrics on the true mesh need a cell with ground truth (a simulated one)."""


def require_ground_truth(config: RunConfig) -> None:
    """Refuse, before anything is built, a config whose cell offers no ground truth.

    Raises:
        NoGroundTruthError: ``config.cell``'s kind has no ground truth.
    """
    if not type(config.cell).has_ground_truth:
        kind = type(config.cell).get_choice_name(type(config.cell))
        raise NoGroundTruthError(f"cell.type {kind}: {NEEDS_TRUTH}")


@dataclass(frozen=True)
class TracePoint:
    """One control tick of an episode, measured on the true mesh (or on the tree's estimate).

    Attributes:
        time_s: the cell's time of the tick, s (sim time in simulation).
        mean_error_m: true ‖ē‖, m; on a cell without ground truth ‖ē‖ of the tree's latest
            estimate, None before the first.
        flatness: true Φ; on a cell without ground truth Φ of the tree's latest estimate, None
            before the first.
        phase: the phase that commanded the tick (``coarse``, ``handoff``, ``servo``, ``done``,
            ``safety``).
    """

    time_s: float
    mean_error_m: float | None
    flatness: float | None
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
        measured_on: what ``point`` is measured on: ``truth`` or ``estimate`` (a cell without
            ground truth).
    """

    point: TracePoint
    estimated_error_m: float | None
    active: str
    feedback: str
    tree_snapshot: str | None = None
    measured_on: str = "truth"


class _EpisodeRecord:
    """What both kinds of episode result share.

    Their JSON (``summary_keys``, then the trace by columns) and the lines of their summary that
    do not depend on what was measured on.
    """

    summary_keys: ClassVar[tuple[str, ...]]
    target: tuple[float, float, float]
    ended_by: str
    safety_fault: str
    stalls: tuple[str, ...]
    placements: tuple[str, ...]
    trace: tuple[TracePoint, ...]
    time_to_converge_s: float | None
    phase_time_s: dict[str, float]
    phase_switches: int
    max_force_n: float

    def _outcome_lines(self) -> list[str]:
        """The target, what ended the episode and, on a timeout, the phase it was in."""
        x, y, yaw = self.target
        lines = [
            f"target          x={x:.3f} m, y={y:.3f} m, yaw={yaw:.1f}°",
            f"ended by        {self.ended_by}"
            + (f" ({self.safety_fault})" if self.safety_fault else ""),
        ]
        if self.ended_by == "timeout" and self.trace:
            lines.append(f"timed out in    the {self.trace[-1].phase} phase")
        return lines

    def _phase_lines(self) -> list[str]:
        """When Done came, the time in each phase, the switches and the largest pad force."""
        converge = (
            "never" if self.time_to_converge_s is None else f"{self.time_to_converge_s:.2f} s"
        )
        phases = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in self.phase_time_s.items())
        return [
            f"time to Done    {converge}",
            f"phase time      {phases}",
            f"phase switches  {self.phase_switches}",
            f"max pad force   {self.max_force_n:.1f} N",
        ]

    def summary(self) -> dict[str, Any]:
        """The summary as plain JSON-able values, keys :attr:`summary_keys`."""
        values = asdict(self)
        summary = {key: values[key] for key in self.summary_keys}
        summary["target"] = list(self.target)
        summary["stalls"] = list(self.stalls)
        summary["placements"] = list(self.placements)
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


@dataclass(frozen=True)
class EpisodeResult(_EpisodeRecord):
    """The outcome of one episode (all errors on the true mesh).

    Attributes:
        terminal_error_m: ‖ē_T‖ at the end, m.
        iou: projected IoU of the final and the target footprints.
        failed: ‖ē_T‖ > 0.05 m (the method's failure rule).
        converged: ‖ē_T‖ ≤ 0.01 m and IoU ≥ 0.9.
        sim_time_s: sim time at the end, s.
        time_to_converge_s: sim time at which the tree declared convergence (last entered
            Done, and stayed there: a placement found off at home withdraws it); for a converged
            episode without that declaration (the w/o VS variant, whose Done is its time
            budget, or a timeout) the end of the episode; None otherwise.
        phase_time_s: sim time commanded by each phase, s.
        phase_switches: number of changes of the commanding phase.
        max_force_n: largest measured pad force magnitude, N.
        ended_by: ``done`` (the tree finished), ``safety`` (a safety stop) or ``timeout``.
        safety_fault: the latched safety fault, '' if none.
        stalls: each time a phase gave up for lack of progress (sim time, phase, why), in order.
        placements: each check of the released panel with the pads home (time, the estimate's
            ‖ē‖, θ and Φ, the verdict), in order; empty without ``tree.placement.check``.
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
    placements: tuple[str, ...]
    terminal_flatness: float
    initial_error_m: float
    initial_flatness: float
    seed: int
    target: tuple[float, float, float]
    trace: tuple[TracePoint, ...] = field(repr=False)

    summary_keys: ClassVar[tuple[str, ...]] = SUMMARY_KEYS

    def format_summary(self) -> str:
        """A human-readable summary, one quantity per line."""
        lines = self._outcome_lines() + [
            f"terminal ‖ē_T‖  {self.terminal_error_m * 1e3:.1f} mm "
            f"(start {self.initial_error_m * 1e3:.1f} mm)",
            f"IoU             {self.iou:.3f}",
            f"flatness Φ      {self.terminal_flatness:.3f} (start {self.initial_flatness:.3f})",
            f"converged       {'yes' if self.converged else 'no'} "
            f"(‖ē_T‖ ≤ {CONVERGED_ERROR_M} m and IoU ≥ {CONVERGED_IOU})",
            f"failed          {'yes' if self.failed else 'no'} (‖ē_T‖ > {FAILURE_ERROR_M} m)",
            f"sim time        {self.sim_time_s:.2f} s",
            *self._phase_lines(),
        ]
        lines += [f"stalled         {stall}" for stall in self.stalls]
        lines += [f"placement       {check}" for check in self.placements]
        return "\n".join(lines)


@dataclass(frozen=True)
class EstimatedEpisodeResult(_EpisodeRecord):
    """The outcome of one episode on a cell without ground truth, measured on the tree's estimate.

    Nothing here is measured on the true mesh: ‖ē‖ and Φ are those of the latest estimate the
    tree had (which may be stale, see ``estimate_age_s``), and convergence is the tree's own
    decision. The method's failure rule and IoU need the true mesh and are not reported.

    Attributes:
        measured_on: always ``estimate``.
        terminal_error_m: estimated ‖ē‖ at the end, m; None if the episode saw no estimate.
        terminal_flatness: estimated Φ at the end; None if the episode saw no estimate.
        estimate_age_s: age of that estimate at the end, s; None without one.
        estimates_seen: distinct estimates the tree received during the episode.
        converged: the tree declared convergence (entered Done, with visual servoing on, and
            stayed there: a placement found off at home withdraws it) and the last check of the
            placement, if any, confirmed it.
        time_s: the cell's time at the end, s.
        time_to_converge_s: the cell's time at which the tree last entered Done, if converged,
            else None.
        phase_time_s: time commanded by each phase, s (ticks times the control period).
        phase_switches: number of changes of the commanding phase.
        max_force_n: largest measured pad force magnitude, N.
        ended_by: ``done`` (the tree finished), ``safety`` (a safety stop) or ``timeout``.
        safety_fault: the latched safety fault, '' if none.
        stalls: each time a phase gave up for lack of progress (time, phase, why), in order.
        placements: each check of the released panel with the pads home (time, the estimate's
            ‖ē‖, θ and Φ, the verdict), in order; empty without ``tree.placement.check``.
        initial_error_m: estimated ‖ē‖ of the episode's first estimate, m; None without one.
        initial_flatness: estimated Φ of the episode's first estimate; None without one.
        seed: the task's seed.
        target: (x, y, yaw) of the target used (m, m, degrees).
        trace: one point per tick, on the estimate.
    """

    terminal_error_m: float | None
    terminal_flatness: float | None
    estimate_age_s: float | None
    estimates_seen: int
    converged: bool
    time_s: float
    time_to_converge_s: float | None
    phase_time_s: dict[str, float]
    phase_switches: int
    max_force_n: float
    ended_by: str
    safety_fault: str
    stalls: tuple[str, ...]
    placements: tuple[str, ...]
    initial_error_m: float | None
    initial_flatness: float | None
    seed: int
    target: tuple[float, float, float]
    trace: tuple[TracePoint, ...] = field(repr=False)
    measured_on: str = "estimate"

    summary_keys: ClassVar[tuple[str, ...]] = ESTIMATED_SUMMARY_KEYS

    def format_summary(self) -> str:
        """A human-readable summary, one quantity per line, every estimated number labelled."""
        lines = [f"measured on     the tree's estimate ({NO_GROUND_TRUTH})", *self._outcome_lines()]
        if self.terminal_error_m is None:
            lines.append(f"estimated ‖ē_T‖ none: no estimate in this episode ({NO_GROUND_TRUTH})")
        else:
            lines += [
                f"estimated ‖ē_T‖ {self.terminal_error_m * 1e3:.1f} mm "
                f"(start {self.initial_error_m * 1e3:.1f} mm; {NO_GROUND_TRUTH})",
                f"estimated Φ     {self.terminal_flatness:.3f} (start {self.initial_flatness:.3f})",
                f"last estimate   {self.estimate_age_s:.2f} s old at the end, "
                f"{self.estimates_seen} estimates in the episode",
            ]
        lines += [
            "converged       "
            + (
                "yes (the tree entered Done)"
                if self.converged
                else "no (the tree did not enter Done)"
            ),
            f"time            {self.time_s:.2f} s on the cell's clock",
            *self._phase_lines(),
            "not measured    true ‖ē_T‖, IoU, the failure rule (they need ground truth)",
        ]
        lines += [f"stalled         {stall}" for stall in self.stalls]
        lines += [f"placement       {check}" for check in self.placements]
        return "\n".join(lines)


ProgressCallback = Callable[[EpisodeProgress], None]


@dataclass(frozen=True)
class _Tick:
    """What an observer measured of one tick, for its recording."""

    vertices: np.ndarray | None
    arms: DualArmState
    phase: str
    status: str
    error: float | None
    flatness: float | None


class _Observer(ABC):
    """What both observers measure every tick: phases, forces, stalls, progress and recording.

    A subclass measures the panel (:meth:`_measure`), logs the tick (:meth:`_log`) and makes the
    result (:meth:`finish`).
    """

    measured_on = "truth"

    def __init__(
        self,
        run: Assembly,
        progress: ProgressCallback | None = None,
        show_tree: bool = False,
        recorder: EpisodeRecorder | None = None,
    ) -> None:
        self.run = run
        self.progress = progress
        self.show_tree = show_tree
        self.recorder = recorder
        self.root = run.tree.root
        self.tasks = next(node for node in self.root.iterate() if node.name == "Tasks")
        self.reader = py_trees.blackboard.Client(name="episode observer")
        keys.register(self.reader, reads=keys.ALL_KEYS)
        self.results: list[EpisodeResult | EstimatedEpisodeResult] = []
        self._index = -1
        self._statuses: tuple[str, ...] = ()
        self.live_tree = LiveSnapshot(run.tree)

    def on_tick(self, index: int) -> None:
        """Measure the tick just run for target ``index``."""
        if index != self._index:
            self._begin(index)
        now = self.run.cell.now()
        estimate = self._read(keys.ESTIMATE)
        vertices, error, flat = self._measure(estimate)
        phase = self._read(keys.PHASE)
        previous = self._trace[-1].phase if self._trace else None
        if self._trace and phase != previous:
            self._switches += 1
        if phase != "done":
            self._converged_at = None  # a rejected placement withdraws the declaration
        elif previous != "done" and self.run.config.tree.visual_servo:
            self._converged_at = now
        self._trace.append(TracePoint(now, error, flat, phase))
        self._phase_ticks[phase] = self._phase_ticks.get(phase, 0) + 1
        arms = self._read(keys.ARMS)
        self._max_force = max(
            self._max_force, *(float(np.linalg.norm(a.force)) for a in (arms.left, arms.right))
        )
        estimated = None if estimate is None else estimate.mean_error_norm
        tip = self.tasks.tip()
        active, feedback = (tip.name, tip.feedback_message) if tip is not None else ("", "")
        snapshot = None
        if self.recorder is not None or self.show_tree:
            snapshot = self.live_tree.text()
        if self.recorder is not None:
            status = f"{active}: {feedback}\n\n{snapshot}"
            self._log(now, estimate, _Tick(vertices, arms, phase, status, error, flat))
        if self.progress is not None:
            changed = self.show_tree and self._tree_statuses() != self._statuses
            if changed:
                self._statuses = self._tree_statuses()
            self.progress(
                EpisodeProgress(
                    self._trace[-1],
                    estimated,
                    active,
                    feedback,
                    snapshot if changed else None,
                    self.measured_on,
                )
            )

    @abstractmethod
    def finish(self, outcome: TargetRun) -> EpisodeResult | EstimatedEpisodeResult:
        """Measure the end of the target that just ended, as the runtime reports it."""

    @abstractmethod
    def _measure(
        self, estimate: FabricEstimate | None
    ) -> tuple[np.ndarray | None, float | None, float | None]:
        """The panel's vertices, ‖ē‖ and Φ this tick."""

    @abstractmethod
    def _log(self, now: float, estimate: FabricEstimate | None, tick: _Tick) -> None:
        """Log the tick to the recording."""

    def _begin(self, index: int) -> None:
        self._index = index
        self._target = self.run.target_meshes[index]
        self._trace: list[TracePoint] = []
        self._phase_ticks: dict[str, int] = {}
        self._switches, self._max_force, self._converged_at = 0, 0.0, None
        self._stalls_before = len(self._read(keys.STALLS) or ())
        self._placements_before = len(self._read(keys.PLACEMENTS) or ())

    def _common(self, outcome: TargetRun) -> dict[str, Any]:
        """The result's fields both observers measure alike."""
        finished, fault = outcome.finished, outcome.fault
        period = self.run.config.control_period_s
        return {
            "phase_time_s": {p: round(n * period, 9) for p, n in self._phase_ticks.items()},
            "phase_switches": self._switches,
            "max_force_n": self._max_force,
            "ended_by": ("safety" if fault else "done") if finished else "timeout",
            "safety_fault": fault,
            "stalls": tuple(self._read(keys.STALLS) or ())[self._stalls_before :],
            "placements": tuple(str(check) for check in self._placements()),
            "seed": int(self.run.config.task.seed),
            "target": self.run.targets[outcome.index].as_tuple(),
            "trace": tuple(self._trace),
        }

    def _placements(self) -> tuple[PlacementCheck, ...]:
        """This target's checks of the released panel."""
        return tuple(self._read(keys.PLACEMENTS) or ())[self._placements_before :]

    def _read(self, key: keys.Key) -> Any:
        return keys.read(self.reader, key)

    def _tree_statuses(self) -> tuple[str, ...]:
        return tuple(f"{node.name}:{node.status.value}" for node in self.root.iterate())


class EpisodeObserver(_Observer):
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
            raise NoGroundTruthError(NEEDS_TRUTH)
        super().__init__(run, progress, show_tree, recorder)
        self.truth = run.cell.observer

    def finish(self, outcome: TargetRun) -> EpisodeResult:
        """Measure the end of the target that just ended, as the runtime reports it."""
        run = self.run
        vertices, terminal_error, terminal_flatness = self._true_state()
        iou = projected_iou(vertices, self._target, run.template.faces)
        converged = terminal_error <= CONVERGED_ERROR_M and iou >= CONVERGED_IOU
        now = run.cell.now()
        converged_at = self._converged_at
        if converged_at is None and converged:
            converged_at = now
        result = EpisodeResult(
            terminal_error_m=terminal_error,
            iou=iou,
            failed=terminal_error > FAILURE_ERROR_M,
            converged=converged,
            sim_time_s=now,
            time_to_converge_s=converged_at,
            terminal_flatness=terminal_flatness,
            initial_error_m=self._initial_error,
            initial_flatness=self._initial_flatness,
            **self._common(outcome),
        )
        self.results.append(result)
        return result

    def _begin(self, index: int) -> None:
        super()._begin(index)
        _, self._initial_error, self._initial_flatness = self._true_state()

    def _measure(self, estimate: FabricEstimate | None) -> tuple[np.ndarray, float, float]:
        return self._true_state()

    def _log(self, now: float, estimate: FabricEstimate | None, tick: _Tick) -> None:
        self.recorder.log_tick(
            now,
            self._read(keys.FRAME),
            None if estimate is None else estimate.vertices,
            tick.vertices,
            self.truth.pad_poses()[:, :3],
            tick.arms,
            tick.phase,
            tick.status,
            None if estimate is None else estimate.mean_error_norm,
            tick.error,
            tick.flatness,
        )

    def _true_state(self) -> tuple[np.ndarray, float, float]:
        vertices = self.truth.vertices()
        return vertices, mean_alignment_error_norm(vertices, self._target), flatness(vertices)


class EstimateObserver(_Observer):
    """Measures every tick on the tree's own estimate, one :class:`EstimatedEpisodeResult` a target.

    For a cell without ground truth (a real one): it reads what the tree reads, the latest
    estimate on the blackboard (``/fabric/estimate``, its age ``/fabric/estimate_age``), the
    measured arm states, the phase, the stalls and the latched fault, and never the simulator.

    Args:
        run: the assembled run.
        progress: called after every tick with an :class:`EpisodeProgress` (``measured_on``
            ``estimate``; its point's ‖ē‖ and Φ are None before the first estimate).
        show_tree: pass the tree's live snapshot to ``progress`` on every status change.
        recorder: the rerun recording to log every tick to, or None.
    """

    measured_on = "estimate"

    def finish(self, outcome: TargetRun) -> EstimatedEpisodeResult:
        """Measure the end of the target that just ended, as the runtime reports it."""
        estimated = [p for p in self._trace if p.mean_error_m is not None]
        first = estimated[0] if estimated else None
        last = estimated[-1] if estimated else None
        age = self._read(keys.ESTIMATE_AGE) if self._read(keys.ESTIMATE) is not None else None
        checks = self._placements()
        converged = self._converged_at is not None and (not checks or checks[-1].confirmed)
        result = EstimatedEpisodeResult(
            terminal_error_m=None if last is None else last.mean_error_m,
            terminal_flatness=None if last is None else last.flatness,
            estimate_age_s=None if age is None else float(age),
            estimates_seen=len(self._stamps),
            converged=converged,
            time_s=self.run.cell.now(),
            time_to_converge_s=self._converged_at if converged else None,
            initial_error_m=None if first is None else first.mean_error_m,
            initial_flatness=None if first is None else first.flatness,
            **self._common(outcome),
        )
        self.results.append(result)
        return result

    def _begin(self, index: int) -> None:
        super()._begin(index)
        self._stamps: set[float] = set()

    def _measure(
        self, estimate: FabricEstimate | None
    ) -> tuple[np.ndarray | None, float | None, float | None]:
        if estimate is None:
            return None, None, None
        self._stamps.add(float(estimate.timestamp))
        return estimate.vertices, estimate.mean_error_norm, float(estimate.flatness)

    def _log(self, now: float, estimate: FabricEstimate | None, tick: _Tick) -> None:
        arms = tick.arms
        self.recorder.log_tick(
            now,
            self._read(keys.FRAME),
            tick.vertices,
            None,
            np.stack([arms.left.position, arms.right.position]),  # measured: no true poses
            arms,
            tick.phase,
            tick.status,
            tick.error,
            None,
            None,
            estimated_flatness=tick.flatness,
        )


@dataclass(frozen=True)
class TaskResult:
    """The outcome of a task.

    Attributes:
        episodes: one result per target reached or tried, in order (:class:`EpisodeResult` on a
            cell with ground truth, else :class:`EstimatedEpisodeResult`).
        timing: how the control loop held its period on the wall clock (real-time cells only).
        cell: what the cell measured of itself (a CAN cell's link: latency, bus load, faults).
    """

    episodes: list[EpisodeResult] | list[EstimatedEpisodeResult]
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
    config: RunConfig,
    progress: ProgressCallback | None = None,
    show_tree: bool = False,
    need_truth: bool = False,
) -> TaskResult:
    """Run the config's task: one result per target reached or tried.

    On a cell with ground truth each result is an :class:`EpisodeResult` (on the true mesh), on
    one without it an :class:`EstimatedEpisodeResult` (on the tree's estimate). A safety stop
    ends the task; the targets after it are not tried.

    Args:
        config: the resolved run config.
        progress: called after every tick with an :class:`EpisodeProgress`.
        show_tree: pass the tree's live snapshot to ``progress`` on every status change.
        need_truth: refuse a cell without ground truth (before it is built).

    Raises:
        ValueError: the config cannot be built (e.g. a target off the camera's view).
        NoGroundTruthError: ``need_truth`` and the cell has no ground truth.
    """
    if need_truth:
        require_ground_truth(config)
    run = assemble(config)
    recorder = None
    try:
        truth = run.cell.observer is not None
        if config.recording.path is not None or config.recording.viewer is not None:
            recorder = EpisodeRecorder(
                config.recording,
                run.template.faces,
                run.target_meshes[0],
                name=recording_name(config),
                properties=recording_properties(config),
                thresholds=plot_thresholds(config),
                ground_truth=truth,
            )
            recorder.log_config(encode(config))
            if config.recording.frames:
                recorder.log_estimator_context(run.cell.pad_radius_m, config.task.seed)
                # both estimate sources call their ``estimator``: record what it is given
                run.estimates.estimator = RecordingEstimator(run.estimates.estimator, recorder)
        observe = EpisodeObserver if truth else EstimateObserver
        observer = observe(run, progress, show_tree, recorder)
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
    """Run a single-target task (:func:`run_task`) and return its one result, on the true mesh.

    Raises:
        ValueError: the task has more than one target, or the config cannot be built.
        NoGroundTruthError: the cell has no ground truth (the protocol's metrics need it).
    """
    if len(config.task.targets) > 1:
        raise ValueError("run_episode runs one target; use run_task for a list of targets")
    return run_task(config, progress, need_truth=True).episodes[0]
