"""The scripted expert: an observation-driven coarse policy that flattens and coarsely aligns.

It stands in for MACT until MACT exists and is MACT's demonstrator (as an algorithmic
supervisor). It sees only what MACT sees — the estimated mesh ``V̂``, the target ``M*``, the
errors ``E_t`` and the arm states ``m_t`` — and outputs the 8-D action ``a_t`` at 20 Hz.

Each time a primitive finishes it chooses the next from the state:

1. **flatten a wrinkle** while the panel is not flat enough: the most voluminous raised region,
   grasped on flat fabric on both sides of its ridge and pulled apart in opposing directions by
   the fabric missing between the grasp points (rest distance minus current distance), then
   released so stretched fabric restores;
2. **coarse rigid alignment** once flat: two well-separated flat points carry the panel by one
   rigid motion towards the target, in bounded steps;
3. **wait lifted** when flat and aligned: the tree's handoff takes over.

A wrinkle that survives ``max_attempts`` pulls (recognised by its location on the template, which
does not move with the panel) is tried across a turned direction, then set aside until a
different primitive has run, so the expert never loops on one wrinkle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from control.policies.base import CoarseObservation
from control.policies.pad_script import (
    PadMotionConfig,
    PadScript,
    rigid_motion,
    straight_pull,
)
from control.policies.wrinkles import (
    PanelGeometry,
    Wrinkle,
    excess_length,
    find_wrinkles,
    flat_vertices,
)
from hardware.interfaces import ArmCommand, DualArmCommand, DualArmState
from perception.metrics import flatness, planar_pose_error
from perception.template import TemplateMesh


@dataclass(frozen=True)
class ExpertConfig:
    """Decision thresholds and step sizes of the scripted expert.

    Attributes:
        motion: pad speeds, forces and tolerances.
        height_tolerance: height above the table that counts as raised, m.
        flat_enough: flatness ``Φ`` above which the expert stops flattening (keep it above the
            tree's handoff threshold so the handoff sees a margin).
        min_wrinkle_height: raised regions lower than this are left alone, m.
        grasp_margin: how far beyond a wrinkle's edge the pads grasp, m.
        edge_margin: grasp points stay this far inside the panel boundary, m.
        pull_overshoot: pull this much beyond the missing length, m.
        max_pull: longest pull of one flattening, m.
        min_pull: shortest pull worth making, m.
        align_tolerance: ``‖ē‖`` below which the expert stops aligning, m.
        angle_tolerance: ``|θ|`` below which the expert stops aligning, rad.
        max_translation_step: longest rigid translation per alignment step, m.
        max_rotation_step: largest rigid rotation per alignment step, rad.
        min_grasp_separation: two grasp points are at least this far apart, m.
        max_grasp_separation: and at most this far (arm reach), m.
        max_attempts: pulls at one wrinkle before it is tried another way.
        control_period: tick length used until two observations give one, s.
    """

    motion: PadMotionConfig = field(default_factory=PadMotionConfig)
    height_tolerance: float = 0.005
    flat_enough: float = 0.98
    min_wrinkle_height: float = 0.006
    grasp_margin: float = 0.03
    edge_margin: float = 0.04
    pull_overshoot: float = 0.005
    max_pull: float = 0.12
    min_pull: float = 0.005
    align_tolerance: float = 0.008
    angle_tolerance: float = np.radians(1.0)
    max_translation_step: float = 0.15
    max_rotation_step: float = np.radians(45.0)
    min_grasp_separation: float = 0.12
    max_grasp_separation: float = 0.45
    max_attempts: int = 3
    control_period: float = 0.05

    def __post_init__(self) -> None:
        positive = (
            "height_tolerance", "min_wrinkle_height", "grasp_margin", "edge_margin", "max_pull",
            "min_pull", "align_tolerance", "angle_tolerance", "max_translation_step",
            "max_rotation_step", "min_grasp_separation", "max_grasp_separation", "control_period",
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not 0.0 < self.flat_enough <= 1.0:
            raise ValueError(f"flat_enough must lie in (0, 1], got {self.flat_enough}")
        if self.min_pull >= self.max_pull:
            raise ValueError(f"min_pull ({self.min_pull}) must be below max_pull ({self.max_pull})")
        if self.min_grasp_separation >= self.max_grasp_separation:
            raise ValueError("min_grasp_separation must be below max_grasp_separation")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")


@dataclass
class _WrinkleRecord:
    rest_centre: np.ndarray
    attempts: int = 0


class ScriptedExpert:
    """Coarse policy of scripted primitives (implements :class:`CoarsePolicy`).

    Args:
        template: the panel template (its rest geometry drives the wrinkle analysis).
        config: thresholds and step sizes.
    """

    def __init__(self, template: TemplateMesh, config: ExpertConfig | None = None) -> None:
        self.config = config or ExpertConfig()
        self.geometry = PanelGeometry(template)
        self.script: PadScript | None = None
        self._records: list[_WrinkleRecord] = []
        self._last_time: float | None = None

    @property
    def activity(self) -> str:
        """What the expert is doing, for feedback messages."""
        if self.script is None:
            return "waiting"
        return f"{self.script.label}: {self.script.stage.value}"

    def reset(self) -> None:
        """Drop the running primitive and the wrinkle history."""
        self.script = None
        self._records = []
        self._last_time = None

    def act(self, observation: CoarseObservation) -> DualArmCommand:
        """The joint action for this tick."""
        dt = self._tick(observation.time)
        if self.script is None or self.script.finished:
            self.script = self.plan(
                observation.estimate.vertices, observation.target, observation.arms
            )
        if self.script is None:
            return DualArmCommand(ArmCommand(), ArmCommand())
        return self.script.step(observation.arms, dt)

    def _tick(self, now: float) -> float:
        dt = self.config.control_period if self._last_time is None else now - self._last_time
        self._last_time = now
        return dt if dt > 0 else self.config.control_period

    def plan(
        self, vertices: np.ndarray, target: np.ndarray, arms: DualArmState
    ) -> PadScript | None:
        """Choose the next primitive from the estimated mesh, the target and the arm state."""
        cfg = self.config
        wrinkles = [
            w
            for w in find_wrinkles(self.geometry, vertices, cfg.height_tolerance)
            if w.peak_height >= cfg.min_wrinkle_height
        ]
        if wrinkles and flatness(vertices, cfg.height_tolerance) < cfg.flat_enough:
            for wrinkle in wrinkles:
                record = self._record(wrinkle)
                if record.attempts >= 2 * cfg.max_attempts:
                    continue
                turn = 0.0 if record.attempts < cfg.max_attempts else np.radians(35.0)
                script = plan_flatten(self.geometry, vertices, wrinkle, arms, cfg, turn)
                if script is not None:
                    record.attempts += 1
                    return script
        pose = planar_pose_error(vertices, target)
        if pose.translation_norm > cfg.align_tolerance or abs(pose.theta) > cfg.angle_tolerance:
            script = plan_alignment(self.geometry, vertices, target, arms, cfg)
            if script is not None:
                self._records = []  # the panel moved: wrinkles get fresh chances
                return script
        return None

    def _record(self, wrinkle: Wrinkle) -> _WrinkleRecord:
        for record in self._records:
            if np.linalg.norm(record.rest_centre - wrinkle.rest_centre) < 0.05:
                return record
        record = _WrinkleRecord(wrinkle.rest_centre)
        self._records.append(record)
        return record


def assign_arms(points: np.ndarray, arms: DualArmState) -> np.ndarray:
    """Order two (2, 2) target points (left arm first) so the pads travel least and do not cross."""
    pads = np.array([arms.left.position[:2], arms.right.position[:2]])
    straight = np.linalg.norm(points - pads, axis=1).sum()
    swapped = np.linalg.norm(points[::-1] - pads, axis=1).sum()
    return points if straight <= swapped else points[::-1]


def flatten_grasps(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    wrinkle: Wrinkle,
    config: ExpertConfig,
    turn: float = 0.0,
) -> tuple[int, int] | None:
    """Two flat vertices on opposite sides of a wrinkle's ridge, or None if a side has none.

    Args:
        geometry: rest-geometry look-ups.
        vertices: (N, 3) estimated mesh.
        wrinkle: the wrinkle to flatten.
        config: margins.
        turn: rotate the pull direction by this angle from the ridge normal, rad.
    """
    c, s = np.cos(turn), np.sin(turn)
    normal = np.array([[c, -s], [s, c]]) @ wrinkle.normal
    xy = np.asarray(vertices, dtype=float)[:, :2]
    candidates = flat_vertices(geometry, vertices, config.height_tolerance, config.edge_margin)
    across = (xy - wrinkle.centre) @ normal
    along = (xy - wrinkle.centre) @ np.array([-normal[1], normal[0]])
    reach = wrinkle.half_width + config.grasp_margin
    chosen = []
    for side in (1.0, -1.0):
        beyond = candidates & (side * across > wrinkle.half_width)
        if not np.any(beyond):
            return None
        distance = np.hypot(side * across - reach, along)
        distance[~beyond] = np.inf
        chosen.append(int(np.argmin(distance)))
    a, b = chosen
    if np.linalg.norm(xy[a] - xy[b]) > config.max_grasp_separation:
        return None
    return a, b


def plan_flatten(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    wrinkle: Wrinkle,
    arms: DualArmState,
    config: ExpertConfig,
    turn: float = 0.0,
) -> PadScript | None:
    """Grasp both sides of a wrinkle and pull them apart by the missing length, then release."""
    grasps = flatten_grasps(geometry, vertices, wrinkle, config, turn)
    if grasps is None:
        return None
    a, b = grasps
    missing = excess_length(geometry, vertices, a, b)
    pull = float(np.clip(missing + config.pull_overshoot, 0.0, config.max_pull))
    if pull < config.min_pull:
        return None
    points = assign_arms(np.asarray(vertices)[[a, b], :2], arms)
    apart = points[1] - points[0]
    apart /= np.linalg.norm(apart)
    displacements = np.array([-0.5 * pull * apart, 0.5 * pull * apart])
    return PadScript(
        points,
        straight_pull(points, displacements),
        drag_duration=0.5 * pull / config.motion.drag_speed,
        config=config.motion,
        label=f"flatten {1000 * wrinkle.peak_height:.0f} mm wrinkle, pull {1000 * pull:.0f} mm",
    )


def alignment_grasps(
    geometry: PanelGeometry, vertices: np.ndarray, config: ExpertConfig
) -> tuple[int, int] | None:
    """Two well-separated flat vertices along the panel's principal axis."""
    xy = np.asarray(vertices, dtype=float)[:, :2]
    candidates = np.flatnonzero(
        flat_vertices(geometry, vertices, config.height_tolerance, config.edge_margin)
    )
    if len(candidates) < 2:
        return None
    centre = xy.mean(axis=0)
    _, _, axes = np.linalg.svd(xy - centre, full_matrices=False)
    along = (xy[candidates] - centre) @ axes[0]
    half_span = 0.5 * min(config.max_grasp_separation, np.ptp(along))
    a = candidates[np.argmin(np.abs(along - 0.8 * half_span))]
    b = candidates[np.argmin(np.abs(along + 0.8 * half_span))]
    if np.linalg.norm(xy[a] - xy[b]) < config.min_grasp_separation:
        return None
    return int(a), int(b)


def plan_alignment(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    target: np.ndarray,
    arms: DualArmState,
    config: ExpertConfig,
) -> PadScript | None:
    """Carry the panel towards the target by one bounded rigid motion."""
    grasps = alignment_grasps(geometry, vertices, config)
    if grasps is None:
        return None
    pose = planar_pose_error(vertices, target)
    scale = min(
        1.0,
        config.max_translation_step / max(pose.translation_norm, 1e-12),
        config.max_rotation_step / max(abs(pose.theta), 1e-12),
    )
    centre = np.asarray(vertices, dtype=float)[:, :2].mean(axis=0)
    points = assign_arms(np.asarray(vertices)[list(grasps), :2], arms)
    translation = -scale * np.array([pose.x, pose.y])
    rotation = -scale * pose.theta
    lever = np.max(np.linalg.norm(points - centre, axis=1))
    travel = max(np.linalg.norm(translation), abs(rotation) * lever)
    return PadScript(
        points,
        rigid_motion(points, centre, translation, rotation),
        drag_duration=travel / config.motion.drag_speed,
        config=config.motion,
        label=f"align: move {1000 * np.linalg.norm(translation):.0f} mm, "
        f"turn {np.degrees(rotation):+.0f} deg",
    )
