"""Rerun recording of an episode: a ``.rrd`` file to open with ``rerun FILE.rrd``, or a live view.

:class:`EpisodeRecorder` writes to a file and, with ``recording.viewer``, streams the same data
live to a viewer it spawns or connects to, on the ``sim_time`` timeline. Every recording carries
its blueprint (:func:`episode_blueprint`), so the viewer opens on rtff's layout. What it logs, by
entity path:

* ``config``: the resolved run config the episode ran with (YAML text, once), and ``legend``:
  what the colours, arrows and lines mean (once);
* ``world/camera`` (the camera's pose, once) with ``world/camera/rgb`` (pinhole and the JPEG
  image) and ``world/camera/depth`` (pinhole and depth in millimetres, every ``depth_stride``-th
  pixel), every ``image_period_s``; both pinholes sit under the camera's pose, so the depth
  projects into the 3-D view;
* ``world/target`` (the flat target mesh ``M*``, once), ``world/true`` (the simulator's mesh)
  and ``world/estimate`` (``V̂``), every ``mesh_period_s``, each coloured by its per-vertex
  alignment error ‖V − V*‖ (green at 0, red at ``error_colour_max_m`` and above);
* ``world/pads`` (both pads' positions) and ``world/pads/force`` (their measured forces as
  arrows), every tick;
* ``plots/error_mm/*`` (true and estimated ‖ē‖ with the handoff and convergence thresholds),
  ``plots/flatness/*`` (true Φ with the handoff threshold) and ``plots/force_n/*`` (each pad's
  F_z with the grasp threshold), every tick;
* on a cell without ground truth (a real one, ``ground_truth=False``) there is no ``world/true``
  and no true series; the pads are at their measured positions, and ``plots/flatness/estimate``
  plots the estimate's Φ;
* ``episode/phase`` (a log line on every phase switch) and ``tree/status`` (the tree's live
  snapshot), every tick;
* with ``recording.frames``, ``estimator/**``: every call of the estimator, losslessly (the
  full-resolution RGB and float32 depth, intrinsics, camera pose, arm states, time, target and
  the estimate it returned), on the ``estimator_call`` timeline as well, in the layout of
  :mod:`hardware.recorded.schema`; :class:`RecordingEstimator` logs them. ``rtff estimate
  --frames`` replays them (:mod:`hardware.recorded`).

The triangles are logged once (static) and the meshes' vertex positions and colours over time.
Images and meshes are the bulk of the file, hence their periods; the rest is small, except the
estimator's lossless frames, which outweigh everything else by far.

:class:`ReplayRecorder` writes the recording of a replay (``rtff estimate --frames --record``):
the replayed estimates beside the recorded run's, with its own blueprint
(:func:`replay_blueprint`).
"""

from __future__ import annotations

import os
import sys
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import yaml

from app.config import SPAWN_VIEWER, RecordingConfig
from hardware.interfaces import DualArmState, RgbdFrame
from hardware.recorded import schema
from perception.estimator import FabricEstimate, FabricStateEstimator

TIMELINE = schema.TIME_TIMELINE
_GREEN = np.array([40, 180, 70], dtype=float)
_RED = np.array([220, 40, 30], dtype=float)
_TARGET_GREY = 160
_FORCE_ARROW_M_PER_N = 0.01  # a 4 N press draws a 4 cm arrow
_THRESHOLD_GREY = [150, 150, 150]
# The viewer's font has no box-drawing glyphs: the tree's lines are drawn with ASCII instead.
_BOX_TO_ASCII = str.maketrans({"│": "|", "├": "+", "└": "`", "─": "-"})


def error_colours(vertices: np.ndarray, target: np.ndarray, max_error_m: float) -> np.ndarray:
    """(N, 3) uint8 colours of the per-vertex errors ‖V − V*‖: green at 0 to red at the max."""
    errors = np.linalg.norm(np.asarray(vertices) - np.asarray(target), axis=1)
    share = np.clip(errors / max_error_m, 0.0, 1.0)[:, None]
    return np.round(_GREEN + share * (_RED - _GREEN)).astype(np.uint8)


@dataclass(frozen=True)
class PlotThresholds:
    """The thresholds drawn as lines in the recording's plots.

    Attributes:
        handoff_error_m: ‖ē‖ below which the coarse stage may hand off (ε_ē), m.
        converged_error_m: ‖ē_T‖ of a converged episode, m.
        handoff_flatness: Φ above which the coarse stage may hand off (ε_Φ).
        grasp_force_n: F_z both pads must reach before servoing (F_z^g), N.
    """

    handoff_error_m: float = 0.05
    converged_error_m: float = 0.01
    handoff_flatness: float = 0.95
    grasp_force_n: float = 2.5


#: Time series: entity, series name, colour.
_SERIES = (
    ("plots/error_mm/true", "true ‖ē‖", [30, 110, 220]),
    ("plots/error_mm/estimate", "estimated ‖ē‖", [240, 140, 20]),
    ("plots/flatness/true", "true Φ", [30, 110, 220]),
    ("plots/force_n/left", "left pad F_z", [200, 60, 160]),
    ("plots/force_n/right", "right pad F_z", [20, 160, 150]),
)
#: The series of a cell without ground truth: no true ones, the estimate's Φ instead.
_SERIES_WITHOUT_TRUTH = tuple(s for s in _SERIES if not s[0].endswith("/true")) + (
    ("plots/flatness/estimate", "estimated Φ", [240, 140, 20]),
)


def _threshold_series(thresholds: PlotThresholds) -> dict[str, tuple[str, float]]:
    """Threshold line entities: their name and value, in the plot's unit."""
    return {
        "plots/error_mm/handoff": (
            f"handoff ε_ē = {thresholds.handoff_error_m * 1000:g} mm",
            thresholds.handoff_error_m * 1000,
        ),
        "plots/error_mm/converged": (
            f"converged ≤ {thresholds.converged_error_m * 1000:g} mm",
            thresholds.converged_error_m * 1000,
        ),
        "plots/flatness/handoff": (
            f"handoff ε_Φ = {thresholds.handoff_flatness:g}",
            thresholds.handoff_flatness,
        ),
        "plots/force_n/grasp": (
            f"grasp F_z^g = {thresholds.grasp_force_n:g} N",
            thresholds.grasp_force_n,
        ),
    }


def _legend(config: RecordingConfig, ground_truth: bool = True) -> str:
    meshes = (
        "*true* = the simulator's mesh, *estimate* = the estimator's"
        if ground_truth
        else "*estimate* = the estimator's (no ground truth on this cell: no true mesh)"
    )
    pads = "points" if ground_truth else "points at their measured positions"
    return (
        f"**Meshes** (3-D view): grey = target M\\*, {meshes}; each vertex coloured by its "
        "alignment error ‖V − V\\*‖ from "
        f"green (0 mm) to red (≥ {config.error_colour_max_m * 1000:g} mm).\n\n"
        f"**Pads**: {pads}; arrows are the measured force on the fabric, "
        f"{_FORCE_ARROW_M_PER_N * 100:g} cm per N.\n\n"
        "**Plots**: grey lines are the tree's thresholds (handoff, servoing) and the protocol's "
        "convergence bound."
    )


def episode_blueprint(end_s: float | None = None) -> rrb.Blueprint:
    """The viewer layout of an episode recording.

    Left: the table in 3-D seen from above (target, true and estimated meshes, pads and their
    forces), with a second tab of the camera and its depth projected into 3-D, over the colour
    legend.
    Middle: the camera's RGB and depth over the ‖ē‖ (mm), Φ and F_z (N) time series. Right: the
    tree's live view over the phase log.

    Args:
        end_s: put the time cursor here (the episode's end, so a finished recording opens on
            its outcome); None leaves it to the viewer.
    """
    table = rrb.Tabs(
        rrb.Spatial3DView(
            name="Table (top-down)",
            origin="world",
            contents=["/world/**", "- /world/camera/**"],
            line_grid=rrb.LineGrid3D(visible=False),
        ),
        rrb.Spatial3DView(
            name="Depth in 3-D",
            origin="world",
            contents=["/world/**", "- /world/camera/rgb/**", "- /world/target/**"],
            line_grid=rrb.LineGrid3D(visible=False),
        ),
    )
    camera = rrb.Horizontal(
        rrb.Spatial2DView(name="Camera RGB", origin="world/camera/rgb"),
        rrb.Spatial2DView(name="Camera depth", origin="world/camera/depth"),
    )
    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            name="‖ē‖ (mm)", origin="plots/error_mm", plot_legend=rrb.Corner2D.LeftBottom
        ),
        rrb.TimeSeriesView(
            name="Φ",
            origin="plots/flatness",
            axis_y=rrb.ScalarAxis(range=(0.0, 1.02)),
            plot_legend=rrb.Corner2D.RightBottom,
        ),
        rrb.TimeSeriesView(
            name="F_z (N)", origin="plots/force_n", plot_legend=rrb.Corner2D.LeftTop
        ),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                table, rrb.TextDocumentView(name="Legend", origin="legend"), row_shares=[5, 1]
            ),
            rrb.Vertical(camera, plots, row_shares=[2, 3]),
            rrb.Vertical(
                rrb.TextDocumentView(name="Behaviour tree", origin="tree"),
                rrb.TextLogView(name="Phase", origin="episode"),
                row_shares=[3, 1],
            ),
            column_shares=[4, 4, 3],
        ),
        rrb.TimePanel(timeline=TIMELINE, duration_cursor=end_s, state="collapsed"),
        collapse_panels=True,
    )


class EpisodeRecorder:
    """Records one episode to a ``.rrd`` file and/or a live viewer; close it when done.

    Use as a context manager or call :meth:`close`.

    Args:
        config: where to record (``path``, ``viewer``; at least one set) and how often.
        faces: (F, 3) the template's triangles.
        target: (N, 3) the target mesh ``M*``.
        name: the recording's name in the viewer (its id is new for every recording, so the
            viewer never merges two runs).
        properties: what made the recording (seed, estimator, coarse policy, commit, ...),
            stored as its recording properties.
        thresholds: the threshold lines of the plots.
        ground_truth: the cell has ground truth; without it (a real cell) there is no
            ``world/true`` mesh and no true series, and ``plots/flatness/estimate`` plots the
            estimate's Φ instead.

    Raises:
        ValueError: ``config`` names neither a file nor a viewer.
    """

    def __init__(
        self,
        config: RecordingConfig,
        faces: np.ndarray,
        target: np.ndarray,
        name: str = "rtff episode",
        properties: dict[str, str] | None = None,
        thresholds: PlotThresholds | None = None,
        ground_truth: bool = True,
    ) -> None:
        if config.path is None and config.viewer is None:
            raise ValueError("a recording needs recording.path, recording.viewer or both")
        self.config = config
        self.faces = np.asarray(faces, dtype=np.uint32)
        self.target = np.asarray(target, dtype=float)
        self.ground_truth = ground_truth
        self._stream = rr.RecordingStream(schema.APPLICATION_ID, recording_id=str(uuid.uuid4()))
        if config.viewer == SPAWN_VIEWER:
            self._spawn_viewer()
        self._stream.set_sinks(*self._sinks(config))
        self._stream.send_blueprint(episode_blueprint())
        self._stream.send_recording_name(name)
        if properties:
            self._stream.send_property("rtff", rr.AnyValues(**properties))
        self._next_image = 0.0
        self._next_mesh = 0.0
        self._camera_logged = False
        self._phase = ""
        self._last_time_s: float | None = None
        self._calls = 0
        self._call_target: np.ndarray | None = None
        self._calls_lock = threading.Lock()
        self._log_static(thresholds or PlotThresholds())

    @staticmethod
    def _sinks(config: RecordingConfig) -> list:
        sinks = []
        if config.path is not None:
            Path(config.path).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(config.path)))
        if config.viewer == SPAWN_VIEWER:
            sinks.append(rr.GrpcSink())
        elif config.viewer is not None:
            sinks.append(rr.GrpcSink(config.viewer))
        return sinks

    def _spawn_viewer(self) -> None:
        # rerun looks its viewer up on PATH: find this environment's even when not activated
        here = str(Path(sys.executable).parent)
        if here not in os.environ.get("PATH", "").split(os.pathsep):
            os.environ["PATH"] = here + os.pathsep + os.environ.get("PATH", "")
        self._stream.spawn(connect=False, hide_welcome_screen=True)

    def _log_static(self, thresholds: PlotThresholds) -> None:
        rec = self._stream
        # The table's frame is z-up; declaring it x-right, y-up, z-toward-the-viewer makes the
        # viewer's default eye look straight down onto the table (a blueprint cannot place it).
        rec.log("world", rr.ViewCoordinates.RUB, static=True)
        legend = _legend(self.config, self.ground_truth)
        rec.log("legend", rr.TextDocument(legend, media_type="text/markdown"), static=True)
        grey = np.full((len(self.target), 3), _TARGET_GREY, np.uint8)
        meshes = ("world/target", "world/true", "world/estimate")
        for entity in meshes if self.ground_truth else ("world/target", "world/estimate"):
            rec.log(entity, rr.Mesh3D.from_fields(triangle_indices=self.faces), static=True)
        self._log_mesh("world/target", self.target, grey, static=True)
        for entity, name, colour in _SERIES if self.ground_truth else _SERIES_WITHOUT_TRUTH:
            rec.log(entity, rr.SeriesLines(names=name, colors=colour, widths=2), static=True)
        self._thresholds = _threshold_series(thresholds)
        for entity, (name, _) in self._thresholds.items():
            rec.log(
                entity,
                rr.SeriesLines(names=name, colors=_THRESHOLD_GREY, widths=1),
                static=True,
            )

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def log_config(self, config: dict) -> None:
        """Store the resolved run config (as YAML text) in the recording, under ``config``."""
        text = yaml.safe_dump(config, sort_keys=False, allow_unicode=True)
        self._stream.log(schema.CONFIG, rr.TextDocument(text), static=True)

    def log_estimator_context(self, pad_radius_m: float, seed: int) -> None:
        """Store what building the estimator took besides the config (``estimator/context``).

        Args:
            pad_radius_m: the cell's pad radius, m.
            seed: the run's seed.
        """
        self._stream.log(
            schema.CONTEXT,
            rr.AnyValues(
                **{
                    schema.CONTEXT_VERSION: schema.SCHEMA_VERSION,
                    schema.CONTEXT_PAD_RADIUS: float(pad_radius_m),
                    schema.CONTEXT_SEED: int(seed),
                }
            ),
            static=True,
        )

    def log_estimator_call(
        self,
        frame: RgbdFrame,
        arms: DualArmState,
        time_s: float,
        target: np.ndarray,
        estimate: FabricEstimate | None,
    ) -> None:
        """Log one call of the estimator, losslessly (see :mod:`hardware.recorded.schema`).

        Safe to call from the estimator's own thread: it sets the times of that thread only.

        Args:
            frame: the frame the estimator was given.
            arms: the arm states it was given.
            time_s: the time it was called at, s.
            target: (N, 3) the target it was given.
            estimate: what it returned (None: no estimate).
        """
        rec = self._stream
        with self._calls_lock:
            index = self._calls
            self._calls += 1
            changed = self._call_target is None or not np.array_equal(self._call_target, target)
            if changed:
                self._call_target = np.array(target, dtype=float)
        rec.set_time(TIMELINE, duration=time_s)
        rec.set_time(schema.CALL_TIMELINE, sequence=index)
        k = frame.intrinsics
        rec.log(
            schema.INPUT,
            rr.AnyValues(
                **{
                    schema.INPUT_CALL_TIME: float(time_s),
                    schema.INPUT_FRAME_TIMESTAMP: float(frame.timestamp),
                    schema.INPUT_INTRINSICS: np.array(
                        [k.width, k.height, k.fx, k.fy, k.cx, k.cy], dtype=float
                    ),
                    schema.INPUT_CAMERA_TO_WORLD: np.asarray(
                        frame.camera_to_world, dtype=float
                    ).ravel(),
                    schema.INPUT_ARMS: arms.as_vector(),
                    schema.INPUT_ARMS_TIMESTAMPS: np.array(
                        [arms.left.timestamp, arms.right.timestamp], dtype=float
                    ),
                }
            ),
        )
        rec.log(schema.RGB, rr.Image(frame.rgb))
        rec.log(schema.DEPTH, rr.DepthImage(frame.depth, meter=1.0, colormap="turbo"))
        if changed:
            vertices = np.asarray(target, dtype=float).ravel()
            rec.log(schema.TARGET, rr.AnyValues(**{schema.TARGET_VERTICES: vertices}))
        output = {schema.OUTPUT_YIELDED: estimate is not None}
        if estimate is not None:
            output[schema.OUTPUT_VERTICES] = np.asarray(estimate.vertices, dtype=float).ravel()
        rec.log(schema.OUTPUT, rr.AnyValues(**output))
        rec.disable_timeline(schema.CALL_TIMELINE)  # the tick's entities are not calls

    def close(self) -> None:
        """Put the time cursor on the last tick, then flush and close the file and the viewer."""
        if self._last_time_s is not None:
            self._stream.send_blueprint(episode_blueprint(end_s=self._last_time_s))
        try:
            self._stream.flush()
        except RuntimeError as error:  # the viewer could not be reached
            raise ConnectionError(
                f"recording.viewer {self.config.viewer}: {error} (is a viewer running? start "
                "one with `rerun`, or use --spawn)"
            ) from None
        finally:
            self._stream.disconnect()

    def log_tick(
        self,
        time_s: float,
        frame: RgbdFrame | None,
        estimate_vertices: np.ndarray | None,
        true_vertices: np.ndarray | None,
        pads: np.ndarray,
        arms: DualArmState,
        phase: str,
        status: str,
        estimated_error_m: float | None,
        true_error_m: float | None,
        true_flatness: float | None,
        estimated_flatness: float | None = None,
    ) -> None:
        """Log one control tick.

        Args:
            time_s: the cell's time of the tick, s (sim time in simulation).
            frame: the tick's camera frame, if any.
            estimate_vertices: (N, 3) the latest estimate ``V̂``, if any.
            true_vertices: (N, 3) the simulator's mesh; None on a cell without ground truth.
            pads: (2, 3) pad positions (bottom face centres): the true ones where the cell has
                ground truth, else the measured ones.
            arms: the measured arm states (their forces).
            phase: the phase that commanded this tick.
            status: the tree's status text.
            estimated_error_m: ‖ē‖ of the estimate, if any.
            true_error_m: true ‖ē‖, m; None without ground truth.
            true_flatness: true Φ; None without ground truth.
            estimated_flatness: Φ of the estimate, plotted where given (a cell without ground
                truth).
        """
        cfg, rec = self.config, self._stream
        rec.set_time(TIMELINE, duration=time_s)
        self._last_time_s = time_s
        if frame is not None and time_s >= self._next_image - 1e-9:
            self._next_image = time_s + cfg.image_period_s
            self._log_frame(frame)
        if time_s >= self._next_mesh - 1e-9:
            self._next_mesh = time_s + cfg.mesh_period_s
            if true_vertices is not None:
                colours = error_colours(true_vertices, self.target, cfg.error_colour_max_m)
                self._log_mesh("world/true", true_vertices, colours)
            if estimate_vertices is not None:
                colours = error_colours(estimate_vertices, self.target, cfg.error_colour_max_m)
                self._log_mesh("world/estimate", estimate_vertices, colours)
        forces = np.stack([arms.left.force, arms.right.force])
        rec.log("world/pads", rr.Points3D(pads, radii=0.01, labels=["left", "right"]))
        rec.log(
            "world/pads/force",
            rr.Arrows3D(origins=pads, vectors=-forces * _FORCE_ARROW_M_PER_N),
        )
        if true_error_m is not None:
            rec.log("plots/error_mm/true", rr.Scalars(true_error_m * 1000))
        if estimated_error_m is not None:
            rec.log("plots/error_mm/estimate", rr.Scalars(estimated_error_m * 1000))
        if true_flatness is not None:
            rec.log("plots/flatness/true", rr.Scalars(true_flatness))
        if estimated_flatness is not None:
            rec.log("plots/flatness/estimate", rr.Scalars(estimated_flatness))
        for entity, (_, value) in self._thresholds.items():
            rec.log(entity, rr.Scalars(value))
        rec.log("plots/force_n/left", rr.Scalars(arms.left.fz))
        rec.log("plots/force_n/right", rr.Scalars(arms.right.fz))
        if phase != self._phase:
            rec.log("episode/phase", rr.TextLog(f"phase: {phase}"))
            self._phase = phase
        rec.log("tree/status", rr.TextDocument(status.translate(_BOX_TO_ASCII)))

    def _log_frame(self, frame: RgbdFrame) -> None:
        cfg, rec = self.config, self._stream
        step = cfg.depth_stride
        depth_m = frame.depth[::step, ::step]
        if not self._camera_logged:
            pose = np.asarray(frame.camera_to_world, dtype=float)
            rec.log(
                "world/camera",
                rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]),
                static=True,
            )
            k = frame.intrinsics
            for entity, scale, shape in (
                ("world/camera/rgb", 1, frame.rgb.shape),
                ("world/camera/depth", step, depth_m.shape),
            ):
                rec.log(
                    entity,
                    rr.Pinhole(
                        focal_length=[k.fx / scale, k.fy / scale],
                        principal_point=[k.cx / scale, k.cy / scale],
                        resolution=[shape[1], shape[0]],
                        image_plane_distance=0.1,
                    ),
                    static=True,
                )
            self._camera_logged = True
        rec.log("world/camera/rgb", rr.Image(frame.rgb).compress(jpeg_quality=cfg.jpeg_quality))
        millimetres = np.round(depth_m * 1000.0)
        depth = np.clip(millimetres, 0, np.iinfo(np.uint16).max).astype(np.uint16)
        rec.log("world/camera/depth", rr.DepthImage(depth, meter=1000.0, colormap="turbo"))

    def _log_mesh(
        self, entity: str, vertices: np.ndarray, colours: np.ndarray, static: bool = False
    ) -> None:
        _log_mesh(self._stream, entity, vertices, colours, static)


class RecordingEstimator:
    """An estimator whose every call is logged to a recording; a ``FabricStateEstimator``.

    It returns what the wrapped estimator returns and logs the call's inputs and result with
    :meth:`EpisodeRecorder.log_estimator_call`; a call that raises is logged as yielding no
    estimate, and the error goes on to the caller.

    Args:
        estimator: the estimator the run uses.
        recorder: the recording to log to.
    """

    def __init__(self, estimator: FabricStateEstimator, recorder: EpisodeRecorder) -> None:
        self.estimator = estimator
        self.recorder = recorder

    def reset(self) -> None:  # noqa: D102
        self.estimator.reset()

    def estimate(  # noqa: D102
        self, frame: RgbdFrame, arms: DualArmState, time: float, target: np.ndarray
    ) -> FabricEstimate | None:
        estimate = None
        try:
            estimate = self.estimator.estimate(frame, arms, time, target)
        finally:
            self.recorder.log_estimator_call(frame, arms, time, target, estimate)
        return estimate


def replay_blueprint() -> rrb.Blueprint:
    """The viewer layout of a replay's estimates (``rtff estimate --frames --record``).

    Left: the table in 3-D (the target, the replayed estimate, the recorded run's estimate and
    the frame's depth). Right: the frame's depth over ‖ē‖ of the replayed estimate and its
    largest vertex distance from the run's (mm).
    """
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name="Replayed estimate", origin="world", line_grid=rrb.LineGrid3D(visible=False)
            ),
            rrb.Vertical(
                rrb.Spatial2DView(name="Frame depth", origin="world/camera/depth"),
                rrb.TimeSeriesView(name="‖ē‖ (mm)", origin="plots/error_mm"),
                rrb.TimeSeriesView(
                    name="From the run's estimate (mm)", origin="plots/difference_mm"
                ),
                row_shares=[2, 1, 1],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        collapse_panels=True,
    )


class ReplayRecorder:
    """Records the estimates of a replay to a ``.rrd`` file, one estimator call at a time.

    What it logs, on the ``sim_time`` timeline (the calls' times): ``world/target`` (grey,
    whenever the target changes), ``world/estimate`` (the replayed estimate, coloured by its
    per-vertex alignment error as in an episode recording), ``world/run_estimate`` (the
    recorded run's estimate, blue, where the recording holds one), ``world/camera/depth`` (the
    frame's depth, in millimetres, under the camera's pose), ``plots/error_mm/estimate`` and
    ``plots/difference_mm/max`` (the largest vertex distance between the two estimates).
    Use as a context manager or call :meth:`close`.

    Args:
        path: the ``.rrd`` file to write.
        faces: (F, 3) the template's triangles.
        config: the resolved config the replay ran with (stored as YAML text).
        error_colour_max_m: per-vertex error drawn fully red, m.
    """

    def __init__(
        self, path: Path, faces: np.ndarray, config: dict, error_colour_max_m: float = 0.05
    ) -> None:
        self.error_colour_max_m = error_colour_max_m
        self._stream = rr.RecordingStream(schema.APPLICATION_ID, recording_id=str(uuid.uuid4()))
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._stream.set_sinks(rr.FileSink(str(path)))
        self._stream.send_blueprint(replay_blueprint())
        self._stream.send_recording_name("rtff estimate --frames")
        rec = self._stream
        rec.log("world", rr.ViewCoordinates.RUB, static=True)
        text = yaml.safe_dump(config, sort_keys=False, allow_unicode=True)
        rec.log(schema.CONFIG, rr.TextDocument(text), static=True)
        triangles = rr.Mesh3D.from_fields(triangle_indices=np.asarray(faces, dtype=np.uint32))
        for entity in ("world/target", "world/estimate", "world/run_estimate"):
            rec.log(entity, triangles, static=True)
        rec.log(
            "plots/error_mm/estimate",
            rr.SeriesLines(names="replayed ‖ē‖", colors=[240, 140, 20], widths=2),
            static=True,
        )
        rec.log(
            "plots/difference_mm/max",
            rr.SeriesLines(names="max vertex distance", colors=[200, 60, 160], widths=2),
            static=True,
        )
        self._target: np.ndarray | None = None
        self._camera: np.ndarray | None = None

    def __enter__(self) -> ReplayRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def log_call(
        self,
        time_s: float,
        frame: RgbdFrame,
        target: np.ndarray,
        estimate: FabricEstimate | None,
        run_vertices: np.ndarray | None,
    ) -> None:
        """Log one replayed call.

        Args:
            time_s: the call's time, s.
            frame: its frame.
            target: (N, 3) its target.
            estimate: the replayed estimate, None when the call yielded none.
            run_vertices: (N, 3) the recorded run's estimate, if any.
        """
        rec = self._stream
        rec.set_time(TIMELINE, duration=time_s)
        if self._target is None or not np.array_equal(self._target, target):
            self._target = np.array(target, dtype=float)
            grey = np.full((len(target), 3), _TARGET_GREY, np.uint8)
            _log_mesh(rec, "world/target", target, grey)
        self._log_depth(frame)
        if run_vertices is not None:
            blue = np.tile(np.array([30, 110, 220], np.uint8), (len(run_vertices), 1))
            _log_mesh(rec, "world/run_estimate", run_vertices, blue)
        if estimate is None:
            return
        colours = error_colours(estimate.vertices, target, self.error_colour_max_m)
        _log_mesh(rec, "world/estimate", estimate.vertices, colours)
        rec.log("plots/error_mm/estimate", rr.Scalars(estimate.mean_error_norm * 1000))
        if run_vertices is not None:
            distance = np.linalg.norm(estimate.vertices - run_vertices, axis=1).max()
            rec.log("plots/difference_mm/max", rr.Scalars(distance * 1000))

    def _log_depth(self, frame: RgbdFrame) -> None:
        rec = self._stream
        pose = np.asarray(frame.camera_to_world, dtype=float)
        if self._camera is None or not np.array_equal(self._camera, pose):
            self._camera = pose
            rec.log("world/camera", rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
            k = frame.intrinsics
            rec.log(
                "world/camera/depth",
                rr.Pinhole(
                    focal_length=[k.fx, k.fy],
                    principal_point=[k.cx, k.cy],
                    resolution=[k.width, k.height],
                    image_plane_distance=0.1,
                ),
            )
        millimetres = np.clip(np.round(frame.depth * 1000.0), 0, np.iinfo(np.uint16).max)
        rec.log(
            "world/camera/depth",
            rr.DepthImage(millimetres.astype(np.uint16), meter=1000.0, colormap="turbo"),
        )

    def close(self) -> None:
        """Flush and close the file."""
        self._stream.flush()
        self._stream.disconnect()


def _log_mesh(
    stream: rr.RecordingStream,
    entity: str,
    vertices: np.ndarray,
    colours: np.ndarray,
    static: bool = False,
) -> None:
    """Log a mesh's vertex positions and colours (its triangles are logged once, static)."""
    mesh = rr.Mesh3D.from_fields(
        vertex_positions=np.asarray(vertices, dtype=np.float32), vertex_colors=colours
    )
    stream.log(entity, mesh, static=static)
