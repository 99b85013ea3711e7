"""One RTFF episode in simulation, end to end: ``rtff run`` and the evaluation harness call this.

:func:`run_episode` builds everything an :class:`EpisodeSpec` describes — the simulated cell
(:class:`~hardware.sim.world.SimWorld`) with a random wrinkled panel, the flat target mesh, the
fabric-state estimator, the coarse policy, the dual-arm controller, the visual-servoing law and
the behaviour tree (:func:`behaviors.tree.create_root`) — and ticks the tree at the control rate
(20 Hz) of sim time until the tree finishes (converged and released, or a safety stop) or the
timeout passes. Metrics are measured on the simulator's *true* mesh, never on the estimate.

The function is pure in its spec: the same spec gives the same :class:`EpisodeResult`, bit for
bit (every random choice is seeded from ``spec.seed`` and the schedule runs on sim time), so
episodes can run in worker processes. It clears the process-wide py_trees blackboard first, so
a process runs one episode at a time (threads would share that blackboard).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import py_trees

from behaviors import keys
from behaviors.config import TreeConfig
from behaviors.tree import create_root
from control.controller import DualArmController
from control.impedance import ImpedanceController
from control.policies.expert import ScriptedExpert
from control.safety_filter import Rectangle
from control.visual_servo import VisualServo
from hardware.sim.materials import load_material
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.estimator import FabricStateEstimator, OracleConfig, OracleEstimator
from perception.metrics import flatness, mean_alignment_error_norm, place_mesh, projected_iou
from perception.template import TemplateMesh, default_panel_path

if TYPE_CHECKING:
    from app.recording import EpisodeRecorder

ESTIMATORS = ("oracle", "learned")
SHIPPED_CHECKPOINT = Path(__file__).resolve().parents[1] / "models" / "gat_default.safetensors"
"""The MeshGAT checkpoint of the default panel that the repository ships."""
COARSE_POLICIES = ("expert", "mact")
FAILURE_ERROR_M = 0.05
"""The method's failure rule: an episode fails when ‖ē_T‖ exceeds this, m."""
CONVERGED_ERROR_M = 0.01
CONVERGED_IOU = 0.9
"""An episode converged when ‖ē_T‖ ≤ ``CONVERGED_ERROR_M`` and IoU ≥ ``CONVERGED_IOU``."""
TARGET_MARGIN_M = 0.02
"""A random target keeps every vertex this far inside the camera's view of the table, m."""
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
    "terminal_flatness",
    "initial_error_m",
    "initial_flatness",
    "seed",
    "target",
)
"""Keys of :meth:`EpisodeResult.summary` (and of its JSON), in order."""

_TARGET_STREAM = 1  # second seed word of the target draw (the wrinkled start uses the seed itself)
_TARGET_DRAWS = 200


class NotAvailableError(RuntimeError):
    """A requested component (learned estimator, MACT) does not exist in this installation."""


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines one episode.

    Attributes:
        seed: seed of the wrinkled start, the random target and every noise source.
        target: (x, y, yaw) of the flat target in Σw (m, m, degrees; yaw 0 points the
            neckline to +y), or None for a random pose with the whole panel inside the camera's
            field of view, drawn from ``seed``.
        template: panel outline (.dxf or .json), or None for the shipped T-shirt front panel.
        fabric: material preset name or a YAML file (see :mod:`hardware.sim.materials`).
        scale: uniform scale of the panel.
        orientation_deg: neckline orientation of the wrinkled start, degrees.
        estimator: ``"oracle"`` (the simulator's true mesh) or ``"learned"`` (segmentation,
            MeshGAT and refinement on the camera's frames; needs ``checkpoint``).
        coarse: coarse policy, ``"expert"`` (the scripted expert) or ``"mact"``.
        visual_servo: False runs the ablation "w/o VS" (coarse policy only, 90 s).
        timeout_s: sim time after which the episode stops, s.
        record: where to write a rerun recording (.rrd), or None for none.
        checkpoint: the MeshGAT checkpoint (.safetensors from ``rtff train-gat``) of the learned
            estimator; unused by the oracle.
        show_tree: pass the tree's live ASCII snapshot to the progress callback on every change.
    """

    seed: int = 0
    target: tuple[float, float, float] | None = None
    template: Path | None = None
    fabric: str = "default"
    scale: float = 1.0
    orientation_deg: float = 0.0
    estimator: str = "oracle"
    coarse: str = "expert"
    visual_servo: bool = True
    timeout_s: float = 180.0
    record: Path | None = None
    show_tree: bool = False
    checkpoint: Path | None = None

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.target is not None:
            target = tuple(float(v) for v in self.target)
            if len(target) != 3 or not all(math.isfinite(v) for v in target):
                raise ValueError(f"target must be three finite numbers x y yaw, got {self.target}")
            object.__setattr__(self, "target", target)
        if self.template is not None:
            object.__setattr__(self, "template", Path(self.template))
        if self.record is not None:
            object.__setattr__(self, "record", Path(self.record))
        if self.checkpoint is not None:
            object.__setattr__(self, "checkpoint", Path(self.checkpoint))
        load_material(self.fabric)  # a ValueError listing the presets if unknown
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale must be finite and > 0, got {self.scale}")
        if not math.isfinite(self.orientation_deg):
            raise ValueError(f"orientation_deg must be finite, got {self.orientation_deg}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.estimator == "learned" and self.checkpoint is None:
            raise ValueError(
                "the learned estimator needs a checkpoint (a MeshGAT .safetensors written by "
                "rtff train-gat)"
            )
        if self.coarse not in COARSE_POLICIES:
            raise ValueError(f"coarse must be one of {COARSE_POLICIES}, got {self.coarse!r}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"timeout_s must be finite and > 0, got {self.timeout_s}")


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
        tree_snapshot: the tree's live ASCII snapshot when ``show_tree`` is set and the tree's
            statuses changed this tick, else None.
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
        terminal_flatness: true Φ at the end.
        initial_error_m: true ‖ē‖ at the start, m.
        initial_flatness: true Φ at the start.
        seed: the spec's seed.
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
        return "\n".join(lines)


ProgressCallback = Callable[[EpisodeProgress], None]


def load_template(spec: EpisodeSpec) -> TemplateMesh:
    """The spec's panel template at its scale."""
    return TemplateMesh.load(spec.template or default_panel_path(), scale=spec.scale)


def camera_view(controller: DualArmController) -> Rectangle:
    """The part of the table the camera sees and the pads may reach (the controller's view)."""
    safety = controller.config.safety
    view, table = safety.camera_view, safety.table
    return Rectangle(
        max(view.x_min, table.x_min),
        min(view.x_max, table.x_max),
        max(view.y_min, table.y_min),
        min(view.y_max, table.y_max),
    )


def sample_target(
    template: TemplateMesh, seed: int, view: Rectangle, margin_m: float = TARGET_MARGIN_M
) -> tuple[float, float, float]:
    """A random target (x m, y m, yaw degrees) with the whole panel ``margin_m`` inside ``view``.

    The yaw is uniform on [-180°, 180°); the position uniform over the positions where the turned
    panel fits. Deterministic in ``seed``.

    Raises:
        ValueError: the panel does not fit into the view at the drawn orientations.
    """
    rng = np.random.default_rng((seed, _TARGET_STREAM))
    for _ in range(_TARGET_DRAWS):
        yaw = float(rng.uniform(-180.0, 180.0))
        turned = place_mesh(template.vertices, 0.0, 0.0, math.radians(yaw))[:, :2]
        lower = view.lower + margin_m - turned.min(axis=0)
        upper = view.upper - margin_m - turned.max(axis=0)
        if np.all(lower <= upper):
            x, y = rng.uniform(lower, upper)
            return float(x), float(y), yaw
    raise ValueError(
        f"the panel ({np.ptp(template.vertices[:, 0]):.2f} m x "
        f"{np.ptp(template.vertices[:, 1]):.2f} m) does not fit into the camera view {view} "
        f"with a {margin_m} m margin"
    )


def _require_available(spec: EpisodeSpec) -> None:
    """Raise :class:`NotAvailableError` before anything is built if a component is missing."""
    if spec.coarse == "mact":
        raise NotAvailableError("the MACT coarse policy is not available yet; use --coarse expert")
    if spec.estimator == "learned":
        try:
            from perception.learned_estimator import load_learned_estimator  # noqa: F401
        except ImportError as error:
            raise NotAvailableError(
                "the learned estimator is not available yet (perception.learned_estimator."
                "load_learned_estimator is missing); use --estimator oracle"
            ) from error


def _learned_estimator(
    spec: EpisodeSpec, template: TemplateMesh, target: np.ndarray, pad_radius_m: float
) -> FabricStateEstimator | None:
    """The learned estimator if the spec asks for it, else None.

    Built before the simulator, so a bad checkpoint fails fast. Its segmenter removes the
    simulated pads by their radius, as the synthetic data's segmenter did.
    """
    if spec.estimator != "learned":
        return None
    from perception.learned_estimator import load_learned_estimator
    from perception.segmentation import GeometricSegmenter, GeometricSegmenterConfig

    segmenter = GeometricSegmenter(GeometricSegmenterConfig().with_round_pads(pad_radius_m))
    return load_learned_estimator(spec.checkpoint, template, target, segmenter=segmenter)


class _Episode:
    """The built world, tree and readers of one episode."""

    def __init__(self, spec: EpisodeSpec) -> None:
        _require_available(spec)
        py_trees.blackboard.Blackboard.clear()
        self.template = template = load_template(spec)
        controller = DualArmController()
        view = camera_view(controller)
        self.target_pose = spec.target or sample_target(template, spec.seed, view)
        x, y, yaw = self.target_pose
        self.target = place_mesh(template.vertices, x, y, math.radians(yaw))
        world_config = SimWorldConfig(material=spec.fabric, seed=spec.seed)
        learned = _learned_estimator(spec, template, self.target, world_config.physics.pad_radius_m)
        self.world = SimWorld(
            world_config, template, (ImpedanceController(), ImpedanceController())
        )
        self.world.reset(seed=spec.seed, neckline_deg=spec.orientation_deg)
        self.world.arms.connect()
        self.world.camera.connect()
        estimator = learned or OracleEstimator(
            self.world.truth.vertices, self.target, OracleConfig(seed=spec.seed)
        )
        coarse = ScriptedExpert(template)
        self.config = TreeConfig(
            control_rate_hz=world_config.control_rate_hz, visual_servo=spec.visual_servo
        )
        self.root = create_root(self.config)
        self.tree = py_trees.trees.BehaviourTree(self.root)
        self.tree.setup(
            arms=self.world.arms,
            camera=self.world.camera,
            clock=lambda: self.world.time,
            estimator=estimator,
            controller=controller,
            coarse_policy=coarse,
            visual_servo=VisualServo(),
            template=template,
        )
        self.tasks = next(node for node in self.root.iterate() if node.name == "Tasks")
        self.reader = py_trees.blackboard.Client(name="episode runner")
        keys.register(self.reader, reads=keys.ALL_KEYS)

    def read(self, key: keys.Key) -> Any:
        return keys.read(self.reader, key)

    def true_state(self) -> tuple[np.ndarray, float, float]:
        vertices = self.world.truth.vertices()
        return vertices, mean_alignment_error_norm(vertices, self.target), flatness(vertices)

    def statuses(self) -> tuple[str, ...]:
        return tuple(f"{node.name}:{node.status.value}" for node in self.root.iterate())


def run_episode(spec: EpisodeSpec, progress: ProgressCallback | None = None) -> EpisodeResult:
    """Run one episode in simulation and measure it on the true mesh.

    Args:
        spec: what to run.
        progress: called after every tick with an :class:`EpisodeProgress`.

    Returns:
        The episode's metrics and per-tick trace.

    Raises:
        NotAvailableError: the spec asks for a component that does not exist yet.
        ValueError: the spec cannot be built (e.g. the panel does not fit the camera view).
    """
    episode = _Episode(spec)
    recorder = None
    if spec.record is not None:
        from app.recording import EpisodeRecorder

        recorder = EpisodeRecorder(
            spec.record, episode.template.faces, episode.target, name=f"rtff seed {spec.seed}"
        )
    try:
        return _run(spec, episode, progress, recorder)
    finally:
        if recorder is not None:
            recorder.close()


def _run(
    spec: EpisodeSpec,
    episode: _Episode,
    progress: ProgressCallback | None,
    recorder: EpisodeRecorder | None,
) -> EpisodeResult:
    world, period = episode.world, episode.world.control_period_s
    _, initial_error, initial_flatness = episode.true_state()
    trace: list[TracePoint] = []
    phase_ticks: dict[str, int] = {}
    switches, max_force, converged_at = 0, 0.0, None
    statuses: tuple[str, ...] = ()
    finished = False
    for _ in range(round(spec.timeout_s / period)):
        episode.tree.tick()
        now = world.time
        vertices, error, flat = episode.true_state()
        phase = episode.read(keys.PHASE)
        if trace and phase != trace[-1].phase:
            switches += 1
        if phase == "done" and converged_at is None and spec.visual_servo:
            converged_at = now
        trace.append(TracePoint(now, error, flat, phase))
        phase_ticks[phase] = phase_ticks.get(phase, 0) + 1
        arms = episode.read(keys.ARMS)
        max_force = max(
            max_force, *(float(np.linalg.norm(a.force)) for a in (arms.left, arms.right))
        )
        estimate = episode.read(keys.ESTIMATE)
        estimated = None if estimate is None else estimate.mean_error_norm
        tip = episode.tasks.tip()
        active, feedback = (tip.name, tip.feedback_message) if tip is not None else ("", "")
        snapshot = None
        if recorder is not None or spec.show_tree:
            snapshot = py_trees.display.ascii_tree(episode.root, show_status=True)
        if recorder is not None:
            recorder.log_tick(
                now,
                episode.read(keys.FRAME),
                None if estimate is None else estimate.vertices,
                vertices,
                world.truth.pad_poses()[:, :3],
                arms,
                phase,
                f"{active}: {feedback}\n\n{snapshot}",
                estimated,
                error,
                flat,
            )
        if progress is not None:
            changed = spec.show_tree and episode.statuses() != statuses
            if changed:
                statuses = episode.statuses()
            point = trace[-1]
            progress(
                EpisodeProgress(point, estimated, active, feedback, snapshot if changed else None)
            )
        if episode.root.status == py_trees.common.Status.SUCCESS:
            finished = True
            break
        world.step()
    vertices, terminal_error, terminal_flatness = episode.true_state()
    fault = episode.read(keys.FAULT) or ""
    iou = projected_iou(vertices, episode.target, episode.template.faces)
    converged = terminal_error <= CONVERGED_ERROR_M and iou >= CONVERGED_IOU
    if converged_at is None and converged:
        converged_at = world.time
    return EpisodeResult(
        terminal_error_m=terminal_error,
        iou=iou,
        failed=terminal_error > FAILURE_ERROR_M,
        converged=converged,
        sim_time_s=world.time,
        time_to_converge_s=converged_at,
        phase_time_s={phase: round(ticks * period, 9) for phase, ticks in phase_ticks.items()},
        phase_switches=switches,
        max_force_n=max_force,
        ended_by=("safety" if fault else "done") if finished else "timeout",
        safety_fault=fault,
        terminal_flatness=terminal_flatness,
        initial_error_m=initial_error,
        initial_flatness=initial_flatness,
        seed=int(spec.seed),
        target=episode.target_pose,
        trace=tuple(trace),
    )
