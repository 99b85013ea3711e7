"""The one typed config tree of a run: :class:`RunConfig` and its sections.

Every command builds a :class:`RunConfig` from a YAML file (``app/configs/default.yaml`` unless
``--config`` names another), its shortcut flags and dotted ``--set key=value`` overrides (see
:mod:`app.config_files`). The plug-in points are draccus choice types, each selected by its
``type`` key: ``cell`` (:class:`~hardware.cell.CellConfig`), ``estimator``
(:class:`~perception.estimator.EstimatorConfig`) and ``coarse``
(:class:`~control.policies.base.CoarsePolicyConfig`).

Values that follow from others are derived here, once, and never restated: the control period
of the safety filter, the smoothers and the expert from ``control_rate_hz``; the expert's
and the handoff's grasp-point workspace from the safety filter's table, camera view and margin
(where the pads may go); the view that targets must fit
from the table and the camera view. A derived field is marked with ``derived_from`` in its
metadata; a config that sets one to another value is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

from behaviors.config import TreeConfig
from control.controller import ControllerConfig
from control.impedance import ImpedanceConfig
from control.policies.base import CoarsePolicyConfig
from control.policies.expert import ExpertConfig
from control.safety_filter import Rectangle
from control.visual_servo import VisualServoConfig
from hardware.cell import CellConfig
from hardware.sim.cell import SimCellConfig
from perception.estimator import EstimatorConfig
from perception.learned_estimator_config import LearnedEstimatorConfig
from perception.outline import UNIT_SCALE
from perception.template import TemplateMesh, default_panel_path

SHIPPED_CHECKPOINT = Path(
    str(resources.files("perception") / "checkpoints" / "gat_default.safetensors")
)
"""The MeshGAT checkpoint of the default panel that the package ships (package data)."""

SHIPPED_ANY_PANEL_CHECKPOINT = Path(
    str(resources.files("perception") / "checkpoints" / "gat_any.safetensors")
)
"""The shipped MeshGAT checkpoint trained across panels, which serves any panel."""


@dataclass(frozen=True)
class PanelConfig:
    """The fabric panel.

    Attributes:
        template: its CAD outline (.dxf or .json, or an AAMA / ASTM garment pattern file), or
            None for the shipped T-shirt front panel.
        scale: uniform scale of the panel.
        piece: the piece of a pattern file (needed where it holds several).
        size: the piece's size (needed where it comes in several).
        unfold: mirror a piece cut on the fold into the whole panel.
        units: units of the outline file where it states none (m, cm, mm, in, ft).
    """

    template: Path | None = None
    scale: float = 1.0
    piece: str | None = None
    size: str | None = None
    unfold: bool = True
    units: str | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale must be finite and > 0, got {self.scale}")
        if self.units is not None and self.units not in UNIT_SCALE:
            raise ValueError(
                f"units must be one of {sorted(UNIT_SCALE)} or null, got {self.units!r}"
            )
        if self.template is None and (self.piece is not None or self.size is not None):
            raise ValueError("piece and size choose a piece of a pattern file: set template too")

    @property
    def is_default(self) -> bool:
        """Whether this is the shipped T-shirt front panel at scale 1."""
        default = self.template is None or (
            Path(self.template).resolve() == default_panel_path().resolve() and self.piece is None
        )
        return default and self.scale == 1.0

    def load(self) -> TemplateMesh:
        """The panel's template mesh at its scale."""
        return TemplateMesh.load(
            self.template or default_panel_path(),
            scale=self.scale,
            units=self.units,
            piece=self.piece,
            size=self.size,
            unfold=self.unfold,
        )


def shipped_checkpoint(panel: PanelConfig) -> Path:
    """The shipped checkpoint a panel gets: the default panel's own, any other the any-panel one.

    Without the any-panel checkpoint (a checkout that lacks it) every panel gets the default
    panel's, which refuses other panels with a message that says what to run.
    """
    if panel.is_default or not SHIPPED_ANY_PANEL_CHECKPOINT.is_file():
        return SHIPPED_CHECKPOINT
    return SHIPPED_ANY_PANEL_CHECKPOINT


@dataclass(frozen=True)
class TargetConfig:
    """One target pose (see :class:`app.task.TargetPose`).

    Attributes:
        x: x of the panel's centroid in Σw, m.
        y: y of the panel's centroid in Σw, m.
        yaw_deg: rotation about z, degrees (0: neckline to +y).
    """

    x: float
    y: float
    yaw_deg: float

    def __post_init__(self) -> None:
        for name in ("x", "y", "yaw_deg"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")


@dataclass(frozen=True)
class TaskConfig:
    """What the run is to do.

    Attributes:
        targets: the target poses, reached one after the other; empty for one random target
            drawn from ``seed``.
        seed: seed of the wrinkled start, the random target and every noise source.
        orientation_deg: neckline orientation of the wrinkled start, degrees.
        timeout_s: time allowed for each target, s.
        target_margin_m: every target keeps the whole panel this far inside the camera's view
            of the table, m.
    """

    targets: list[TargetConfig] = field(default_factory=list)
    seed: int = 0
    orientation_deg: float = 0.0
    timeout_s: float = 180.0
    target_margin_m: float = 0.02

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if not math.isfinite(self.orientation_deg):
            raise ValueError(f"orientation_deg must be finite, got {self.orientation_deg}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"timeout_s must be finite and > 0, got {self.timeout_s}")
        if not (math.isfinite(self.target_margin_m) and self.target_margin_m >= 0):
            raise ValueError(f"target_margin_m must be finite and >= 0, got {self.target_margin_m}")


SPAWN_VIEWER = "spawn"
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"


@dataclass(frozen=True)
class RecordingConfig:
    """Whether and how much of an episode goes into the recording.

    Attributes:
        path: the ``.rrd`` file to write, or None for no recording.
        viewer: also stream live to a rerun viewer: ``spawn`` starts one, a ``rerun+http://``
            URL connects to a running one (``rerun`` prints its URL), None streams nowhere.
        image_period_s: time between logged RGB-D images, s.
        mesh_period_s: time between logged true and estimated meshes, s.
        depth_stride: keep every n-th depth pixel in both directions.
        jpeg_quality: JPEG quality of the RGB images, 1-100.
        error_colour_max_m: per-vertex error drawn fully red, m.
        frames: also log every call of the estimator losslessly (its full-resolution RGB-D
            frame, arm states, time, target and the estimate it returned;
            :mod:`hardware.recorded.schema`), so ``rtff estimate --frames`` can replay it.
    """

    path: Path | None = None
    viewer: str | None = None
    image_period_s: float = 0.5
    mesh_period_s: float = 0.1
    depth_stride: int = 4
    jpeg_quality: int = 80
    error_colour_max_m: float = 0.05
    frames: bool = False

    def __post_init__(self) -> None:
        for name in ("image_period_s", "mesh_period_s", "error_colour_max_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.depth_stride < 1:
            raise ValueError(f"depth_stride must be >= 1, got {self.depth_stride}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must lie in [1, 100], got {self.jpeg_quality}")
        urls = ("rerun://", "rerun+http://", "rerun+https://")
        if self.viewer not in (None, SPAWN_VIEWER) and not self.viewer.startswith(urls):
            raise ValueError(
                f"viewer must be {SPAWN_VIEWER!r} or a rerun URL such as "
                f"{DEFAULT_VIEWER_URL}, got {self.viewer!r}"
            )


@dataclass(frozen=True)
class RunConfig:
    """The root of the config tree: everything one run is built from.

    Attributes:
        control_rate_hz: tick rate of the tree and of the commands, Hz (the method's 20 Hz).
        estimator_rate_hz: rate of the fabric-state estimator, Hz.
        cell: the cell (``type: sim``).
        panel: the fabric panel.
        task: targets, seed, start and time limits.
        estimator: the fabric-state estimator (``type: oracle | learned``).
        coarse: the coarse policy (``type: expert``).
        tree: the behaviour tree's thresholds, safety limits and handoff.
        controller: the safety filter and the smoothers.
        impedance: the pads' low-level force law (run by the cell's low-level loop).
        visual_servo: the visual-servoing law.
        recording: the rerun recording; ``{seed}`` in its path stands for ``task.seed``.
    """

    control_rate_hz: float = 20.0
    estimator_rate_hz: float = 10.0
    cell: CellConfig = field(default_factory=SimCellConfig)
    panel: PanelConfig = field(default_factory=PanelConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    estimator: EstimatorConfig = field(default_factory=LearnedEstimatorConfig)
    coarse: CoarsePolicyConfig = field(default_factory=ExpertConfig)
    tree: TreeConfig = field(default_factory=TreeConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    impedance: ImpedanceConfig = field(default_factory=ImpedanceConfig)
    visual_servo: VisualServoConfig = field(default_factory=VisualServoConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)

    def __post_init__(self) -> None:
        for name in ("control_rate_hz", "estimator_rate_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.estimator_rate_hz > self.control_rate_hz:
            raise ValueError(
                f"estimator_rate_hz ({self.estimator_rate_hz}) must not exceed control_rate_hz "
                f"({self.control_rate_hz})"
            )
        controller = self.controller.at_rate(self.control_rate_hz)
        workspace = controller.safety.workspace
        bounds = (workspace.x_min, workspace.x_max, workspace.y_min, workspace.y_max)
        grasp_points = replace(self.tree.grasp_points, workspace=bounds)
        derived = {
            "controller": controller,
            "coarse": self.coarse.with_cell(self.control_period_s, bounds),
            "tree": replace(self.tree, grasp_points=grasp_points),
        }
        if isinstance(self.estimator, LearnedEstimatorConfig) and self.estimator.checkpoint is None:
            checkpoint = shipped_checkpoint(self.panel)
            derived["estimator"] = replace(self.estimator, checkpoint=checkpoint)
        path = self.recording.path
        if path is not None and "{seed}" in str(path):
            path = Path(str(path).replace("{seed}", str(self.task.seed)))
            derived["recording"] = replace(self.recording, path=path)
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    @property
    def control_period_s(self) -> float:
        """Length of one tick, s."""
        return 1.0 / self.control_rate_hz

    @property
    def view(self) -> Rectangle:
        """The part of the table the camera sees, where targets must lie."""
        return self.controller.safety.visible_table
