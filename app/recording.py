"""Rerun recording of an episode: a ``.rrd`` file to open with ``rerun FILE.rrd``.

:class:`EpisodeRecorder` writes straight to a file (no viewer is spawned) on the ``sim_time``
timeline. What it logs, by entity path:

* ``config``: the resolved run config the episode ran with (YAML text, once);
* ``world/camera`` (pinhole and pose, once) with ``world/camera/rgb`` (JPEG), and ``depth``
  (millimetres, every ``depth_stride``-th pixel), every ``image_period_s``;
* ``world/target`` (the flat target mesh ``M*``, once), ``world/true`` (the simulator's mesh)
  and ``world/estimate`` (``V̂``), every ``mesh_period_s``, each coloured by its per-vertex
  alignment error ‖V − V*‖ (green at 0, red at ``error_colour_max_m`` and above);
* ``world/pads`` (both pads' positions) and ``world/pads/force`` (their measured forces as
  arrows), ``plots/...`` scalars (true and estimated ‖ē‖, Φ, both F_z), ``episode/phase`` (a
  log line on every phase switch) and ``tree/status`` (the tree's live snapshot), every tick.

The triangles are logged once (static) and the meshes' vertex positions and colours over time.
Images and meshes are the bulk of the file, hence their periods; the rest is small.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import rerun as rr
import yaml

from app.config import RecordingConfig
from hardware.interfaces import DualArmState, RgbdFrame

TIMELINE = "sim_time"
_GREEN = np.array([40, 180, 70], dtype=float)
_RED = np.array([220, 40, 30], dtype=float)
_FORCE_ARROW_M_PER_N = 0.01  # a 4 N press draws a 4 cm arrow


def error_colours(vertices: np.ndarray, target: np.ndarray, max_error_m: float) -> np.ndarray:
    """(N, 3) uint8 colours of the per-vertex errors ‖V − V*‖: green at 0 to red at the max."""
    errors = np.linalg.norm(np.asarray(vertices) - np.asarray(target), axis=1)
    share = np.clip(errors / max_error_m, 0.0, 1.0)[:, None]
    return np.round(_GREEN + share * (_RED - _GREEN)).astype(np.uint8)


class EpisodeRecorder:
    """Writes one episode to a ``.rrd`` file; use as a context manager or call :meth:`close`.

    Args:
        path: the ``.rrd`` file (its folder is created).
        faces: (F, 3) the template's triangles.
        target: (N, 3) the target mesh ``M*``.
        config: what to record how often.
        name: the recording's name in the viewer (its id is new for every recording, so the
            viewer never merges two runs).
        properties: what made the recording (seed, estimator, coarse policy, commit, ...),
            stored as its recording properties.
    """

    def __init__(
        self,
        path: Path,
        faces: np.ndarray,
        target: np.ndarray,
        config: RecordingConfig | None = None,
        name: str = "rtff episode",
        properties: dict[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.config = config or RecordingConfig()
        self.faces = np.asarray(faces, dtype=np.uint32)
        self.target = np.asarray(target, dtype=float)
        self._stream = rr.RecordingStream("rtff", recording_id=str(uuid.uuid4()))
        self._stream.save(self.path)
        self._stream.send_recording_name(name)
        if properties:
            self._stream.send_property("rtff", rr.AnyValues(**properties))
        self._next_image = 0.0
        self._next_mesh = 0.0
        self._camera_logged = False
        self._phase = ""
        self._stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        grey = np.full((len(self.target), 3), 160, np.uint8)
        for entity in ("world/target", "world/true", "world/estimate"):
            self._stream.log(
                entity, rr.Mesh3D.from_fields(triangle_indices=self.faces), static=True
            )
        self._log_mesh("world/target", self.target, grey, static=True)

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def log_config(self, config: dict) -> None:
        """Store the resolved run config (as YAML text) in the recording, under ``config``."""
        text = yaml.safe_dump(config, sort_keys=False, allow_unicode=True)
        self._stream.log("config", rr.TextDocument(text), static=True)

    def close(self) -> None:
        """Flush and close the file."""
        self._stream.flush()
        self._stream.disconnect()

    def log_tick(
        self,
        time_s: float,
        frame: RgbdFrame | None,
        estimate_vertices: np.ndarray | None,
        true_vertices: np.ndarray,
        pads: np.ndarray,
        arms: DualArmState,
        phase: str,
        status: str,
        estimated_error_m: float | None,
        true_error_m: float,
        true_flatness: float,
    ) -> None:
        """Log one control tick.

        Args:
            time_s: sim time of the tick, s.
            frame: the tick's camera frame, if any.
            estimate_vertices: (N, 3) the latest estimate ``V̂``, if any.
            true_vertices: (N, 3) the simulator's mesh.
            pads: (2, 3) true pad positions (bottom face centres).
            arms: the measured arm states (their forces).
            phase: the phase that commanded this tick.
            status: the tree's status text.
            estimated_error_m: ‖ē‖ of the estimate, if any.
            true_error_m: true ‖ē‖, m.
            true_flatness: true Φ.
        """
        cfg, rec = self.config, self._stream
        rec.set_time(TIMELINE, duration=time_s)
        if frame is not None and time_s >= self._next_image - 1e-9:
            self._next_image = time_s + cfg.image_period_s
            self._log_frame(frame)
        if time_s >= self._next_mesh - 1e-9:
            self._next_mesh = time_s + cfg.mesh_period_s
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
        rec.log("plots/error_m/true", rr.Scalars(true_error_m))
        if estimated_error_m is not None:
            rec.log("plots/error_m/estimate", rr.Scalars(estimated_error_m))
        rec.log("plots/flatness/true", rr.Scalars(true_flatness))
        rec.log("plots/force_n/left", rr.Scalars(arms.left.fz))
        rec.log("plots/force_n/right", rr.Scalars(arms.right.fz))
        if phase != self._phase:
            rec.log("episode/phase", rr.TextLog(f"phase: {phase}"))
            self._phase = phase
        rec.log("tree/status", rr.TextDocument(status))

    def _log_frame(self, frame: RgbdFrame) -> None:
        cfg, rec = self.config, self._stream
        if not self._camera_logged:
            k = frame.intrinsics
            pose = np.asarray(frame.camera_to_world, dtype=float)
            rec.log(
                "world/camera",
                rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]),
                static=True,
            )
            rec.log(
                "world/camera",
                rr.Pinhole(
                    focal_length=[k.fx, k.fy],
                    principal_point=[k.cx, k.cy],
                    resolution=[k.width, k.height],
                ),
                static=True,
            )
            self._camera_logged = True
        rec.log("world/camera/rgb", rr.Image(frame.rgb).compress(jpeg_quality=cfg.jpeg_quality))
        step = cfg.depth_stride
        millimetres = np.round(frame.depth[::step, ::step] * 1000.0)
        depth = np.clip(millimetres, 0, np.iinfo(np.uint16).max).astype(np.uint16)
        rec.log("depth", rr.DepthImage(depth, meter=1000.0))

    def _log_mesh(
        self, entity: str, vertices: np.ndarray, colours: np.ndarray, static: bool = False
    ) -> None:
        mesh = rr.Mesh3D.from_fields(
            vertex_positions=np.asarray(vertices, dtype=np.float32), vertex_colors=colours
        )
        self._stream.log(entity, mesh, static=static)
