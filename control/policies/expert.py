"""The scripted expert: an observation-driven coarse policy that flattens and coarsely aligns.

It stands in for MACT until MACT exists and is MACT's demonstrator (as an algorithmic
supervisor). It sees only what MACT sees — the estimated mesh ``V̂``, the target ``M*``, the
errors ``E_t`` and the arm states ``m_t`` — and outputs the 8-D action ``a_t`` at 20 Hz.

Each time a primitive finishes it chooses the next from the state:

1. **coarse rigid alignment first** once the panel is nearly flat (``Φ ≥ align_flatness``) but
   still far from the target: two well-separated flat points carry the panel by one rigid
   motion towards the target, in bounded steps (the handoff needs flat *and* aligned);
2. **flatten a wrinkle** while ``Φ < flat_enough``, most voluminous raised region first: of the
   pairs of flat grasp points whose segment crosses it, the one with the most fabric missing
   between them (rest distance minus current distance) is pressed and pulled apart in opposing
   directions by that length, then released so stretched fabric restores. Pulling the bunched
   length straight works for one ridge and for a branched network alike (one branch per pull);
3. **restore a rim piece** where no flat pair spans the wrinkle (a rolled edge, a flap folded
   over, a crumpled corner): one pad holds the flat body, the other presses the displaced
   piece and carries it back to where the body's pose says it belongs, pulling away from the
   anchor;
4. **fine rigid alignment** once flat enough, to ``align_tolerance``;
5. **wait lifted** when flat and aligned: the tree's handoff takes over.

The two-pad pulls lengthen the pad distance up to the grasped fabric's rest length; the caller
passes :func:`control.grasp_span.grasp_span` to the controller so the safety filter allows
that. A drag the fabric holds back ends early (see :class:`PadMotionConfig`).

For demonstrations, ``grasp_displacement`` can displace a primitive's grasp from the chosen
point (one pad, a seeded random offset; off by default, and then no draw is made).

A wrinkle that survives a pull (recognised by its location on the template, which does not move
with the panel) is tried again with a different grasp pair, at most ``max_attempts`` times, then
set aside until a different primitive has run, so the expert never loops on one wrinkle.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from control.grasp_span import grasped_vertex
from control.policies.base import CoarseObservation, CoarsePolicyConfig, CoarsePolicyContext
from control.policies.pad_script import (
    PadMotionConfig,
    PadScript,
    rigid_motion,
    straight_pull,
)
from control.policies.wrinkles import (
    PanelGeometry,
    Wrinkle,
    body_pose,
    excess_length,
    find_wrinkles,
    flat_vertices,
)
from hardware.interfaces import ArmCommand, DualArmCommand, DualArmState
from perception.metrics import flatness, planar_pose_error
from perception.template import TemplateMesh


@dataclass(frozen=True)
class GraspDisplacementConfig:
    """Grasps displaced from the chosen point, a perturbation of demonstrations (off by default).

    Each time the expert starts a primitive, with probability ``probability`` one pad (drawn)
    lands a random planar offset (uniform direction, length uniform in ``distance_m``) off its
    planned grasp point and drags along the planned path shifted with it; the expert plans its
    next primitive from the state that leaves, as an operator recovers from a slipped grasp.

    Attributes:
        probability: chance that a primitive's grasp is displaced, in [0, 1] (0: never).
        distance_m: (min, max) length of the displacement, m.
        seed: seed of the draws.
    """

    probability: float = 0.0
    distance_m: tuple[float, float] = (0.01, 0.03)
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"probability must lie in [0, 1], got {self.probability}")
        low, high = (float(v) for v in self.distance_m)
        if not (np.isfinite(high) and 0.0 <= low <= high):
            raise ValueError(f"distance_m must be (min, max) with 0 <= min <= max, got {low, high}")
        object.__setattr__(self, "distance_m", (low, high))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")


@dataclass(frozen=True)
class GraspDisplacement:
    """One displaced grasp the expert made.

    Attributes:
        time: when the primitive started, s.
        arm: ``"left"`` or ``"right"``.
        offset: (x, y) offset from the planned grasp point, m.
        primitive: the primitive's label.
    """

    time: float
    arm: str
    offset: tuple[float, float]
    primitive: str


@CoarsePolicyConfig.register_subclass("expert")
@dataclass(frozen=True)
class ExpertConfig(CoarsePolicyConfig):
    """Decision thresholds and step sizes of the scripted expert.

    Attributes:
        motion: pad speeds, forces and tolerances.
        height_tolerance: height above the table that counts as raised, m.
        flat_enough: flatness ``Φ`` above which the expert stops flattening (keep it above the
            tree's handoff threshold so the handoff sees a margin).
        min_wrinkle_height: raised regions lower than this are left alone, m.
        grasp_margin: a flattening grasp keeps this distance from every raised vertex, m (the
            pad's radius and a little more, so the pad lands on flat fabric).
        edge_margin: grasp points stay this far inside the panel boundary, m.
        crossing_tolerance: a pull's grasp pair must pass this close to a raised vertex of the
            wrinkle, m.
        separation_cost: score a grasp pair loses per metre of separation (m of excess per m).
        excess_per_height: a pull across a wrinkle must win back at least this many metres of
            fabric per metre of the wrinkle's height (else the pair misses what holds it up).
        retry_distance: a pair with both grasps this close to a tried pair's counts as the
            same grasp, m.
        pull_overshoot: pull this much beyond the missing length, m.
        max_pull: longest pull of one flattening, m.
        min_pull: shortest pull worth making, m.
        align_flatness: once ``Φ`` reaches this, a pose error beyond ``coarse_translation`` or
            ``coarse_angle`` is corrected before the last wrinkles (the handoff needs both).
        coarse_translation: see ``align_flatness``, m.
        coarse_angle: see ``align_flatness``, rad.
        align_tolerance: ``‖ē‖`` below which the expert stops aligning, m.
        angle_tolerance: ``|θ|`` below which the expert stops aligning, rad.
        max_translation_step: longest rigid translation per alignment step, m.
        max_rotation_step: largest rigid rotation per alignment step, rad.
        min_grasp_separation: two grasp points are at least this far apart, m.
        max_grasp_separation: and at most this far (arm reach), m.
        max_attempts: pulls at one wrinkle (each with a different grasp pair) before it is set
            aside until another primitive has run.
        workspace: (x_min, x_max, y_min, y_max) where the pads may go, m (the safety filter's
            workspace: table and camera view less its margin).
        control_period: tick length used until two observations give one, s.
        grasp_displacement: displaced grasps for demonstrations (off by default).
    """

    motion: PadMotionConfig = field(default_factory=PadMotionConfig)
    height_tolerance: float = 0.005
    flat_enough: float = 0.98
    min_wrinkle_height: float = 0.006
    grasp_margin: float = 0.025
    edge_margin: float = 0.015
    crossing_tolerance: float = 0.01
    separation_cost: float = 0.05
    excess_per_height: float = 0.3
    retry_distance: float = 0.03
    pull_overshoot: float = 0.005
    max_pull: float = 0.12
    min_pull: float = 0.005
    align_flatness: float = 0.95
    coarse_translation: float = 0.03
    coarse_angle: float = np.radians(10.0)
    align_tolerance: float = 0.008
    angle_tolerance: float = np.radians(1.0)
    max_translation_step: float = 0.15
    max_rotation_step: float = np.radians(45.0)
    min_grasp_separation: float = 0.12
    max_grasp_separation: float = 0.45
    max_attempts: int = 4
    workspace: tuple[float, float, float, float] = field(
        default=(-0.47, 0.47, -0.37, 0.37),
        metadata={"derived_from": "controller.safety (table ∩ camera_view less workspace_margin)"},
    )
    control_period: float = field(default=0.05, metadata={"derived_from": "control_rate_hz"})
    grasp_displacement: GraspDisplacementConfig = field(default_factory=GraspDisplacementConfig)

    def __post_init__(self) -> None:
        positive = (
            "height_tolerance", "min_wrinkle_height", "grasp_margin", "edge_margin", "max_pull",
            "min_pull", "align_tolerance", "angle_tolerance", "max_translation_step",
            "max_rotation_step", "min_grasp_separation", "max_grasp_separation", "control_period",
            "crossing_tolerance", "retry_distance", "coarse_translation", "coarse_angle",
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        for name in ("flat_enough", "align_flatness"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in (0, 1], got {getattr(self, name)}")
        if not (np.isfinite(self.excess_per_height) and self.excess_per_height >= 0):
            raise ValueError(
                f"excess_per_height must be finite and >= 0, got {self.excess_per_height}"
            )
        if self.min_pull >= self.max_pull:
            raise ValueError(f"min_pull ({self.min_pull}) must be below max_pull ({self.max_pull})")
        if self.min_grasp_separation >= self.max_grasp_separation:
            raise ValueError("min_grasp_separation must be below max_grasp_separation")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")
        if not (np.isfinite(self.separation_cost) and self.separation_cost >= 0):
            raise ValueError(f"separation_cost must be finite and >= 0, got {self.separation_cost}")
        x_min, x_max, y_min, y_max = self.workspace
        if not (x_max - x_min > self.max_pull and y_max - y_min > self.max_pull):
            raise ValueError(
                f"workspace {self.workspace} must be wider than max_pull on both axes "
                "(x_min < x_max, y_min < y_max)"
            )

    @property
    def workspace_lower(self) -> np.ndarray:
        """(2,) lower-left corner of the pads' workspace, m."""
        return np.array([self.workspace[0], self.workspace[2]])

    @property
    def workspace_upper(self) -> np.ndarray:
        """(2,) upper-right corner of the pads' workspace, m."""
        return np.array([self.workspace[1], self.workspace[3]])

    def with_cell(  # noqa: D102
        self, control_period_s: float, workspace: tuple[float, float, float, float]
    ) -> ExpertConfig:
        return replace(self, control_period=control_period_s, workspace=tuple(workspace))

    def build(self, context: CoarsePolicyContext) -> ScriptedExpert:  # noqa: D102
        return ScriptedExpert(context.template, self)


@dataclass
class _WrinkleRecord:
    rest_centre: np.ndarray
    attempts: int = 0
    tried: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)


def _nearest(vertices: np.ndarray, point: np.ndarray) -> int:
    return int(np.argmin(np.linalg.norm(np.asarray(vertices)[:, :2] - point, axis=1)))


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
        self.displacements: list[GraspDisplacement] = []
        self._records: list[_WrinkleRecord] = []
        self._last_time: float | None = None
        self._displacement_rng = np.random.default_rng(self.config.grasp_displacement.seed)

    @property
    def activity(self) -> str:
        """What the expert is doing, for feedback messages."""
        if self.script is None:
            return "waiting"
        return f"{self.script.label}: {self.script.stage.value}"

    def reset(self) -> None:
        """Drop the running primitive and the wrinkle history (not the displacements' log)."""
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
            if self.script is not None:
                self.script = self._displace(self.script, observation.time)
        if self.script is None:
            return DualArmCommand(ArmCommand(), ArmCommand())
        return self.script.step(observation.arms, dt)

    def _displace(self, script: PadScript, now: float) -> PadScript:
        """``script``, or with probability ``grasp_displacement.probability`` one pad displaced."""
        cfg = self.config.grasp_displacement
        if cfg.probability == 0.0:
            return script
        rng = self._displacement_rng
        if rng.uniform() >= cfg.probability:
            return script
        side = int(rng.integers(2))
        heading = rng.uniform(0.0, 2.0 * np.pi)
        offset = rng.uniform(*cfg.distance_m) * np.array([np.cos(heading), np.sin(heading)])
        offsets = np.zeros((2, 2))
        offsets[side] = offset
        arm = ("left", "right")[side]
        self.displacements.append(
            GraspDisplacement(now, arm, (float(offset[0]), float(offset[1])), script.label)
        )
        return script.displaced(offsets)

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
        phi = flatness(vertices, cfg.height_tolerance)
        pose = planar_pose_error(vertices, target)
        far = pose.translation_norm > cfg.coarse_translation or abs(pose.theta) > cfg.coarse_angle
        if phi >= cfg.align_flatness and far:
            script = self._align(vertices, target, arms)
            if script is not None:
                return script
        if wrinkles and phi < cfg.flat_enough:
            for wrinkle in wrinkles:
                record = self._record(wrinkle)
                if record.attempts >= cfg.max_attempts:
                    continue
                script = plan_flatten(self.geometry, vertices, wrinkle, arms, cfg, record.tried)
                if script is None:
                    script = plan_restore(self.geometry, vertices, wrinkle, arms, cfg, record.tried)
                if script is not None:
                    record.attempts += 1
                    rest = self.geometry.template.vertices[:, :2]
                    grasped = [_nearest(vertices, point) for point in script.grasps]
                    record.tried.append((rest[grasped[0]], rest[grasped[1]]))
                    return script
        if pose.translation_norm > cfg.align_tolerance or abs(pose.theta) > cfg.angle_tolerance:
            return self._align(vertices, target, arms)
        return None

    def _align(self, vertices: np.ndarray, target: np.ndarray, arms: DualArmState):
        script = plan_alignment(self.geometry, vertices, target, arms, self.config)
        if script is not None:
            self._records = []  # the panel moved: wrinkles get fresh chances
        return script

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
    avoid: Sequence[tuple[np.ndarray, np.ndarray]] = (),
) -> tuple[int, int] | None:
    """Two flat vertices across a wrinkle with the most fabric missing between them.

    Every pair of grasp candidates (flat, inside the panel, clear of raised fabric by
    ``grasp_margin`` and within reach) whose connecting segment passes over the wrinkle is scored
    by its excess length (rest distance minus current distance: the fabric bunched up between
    them), less ``separation_cost`` per metre of separation, so of two pairs that span the same
    bunched fabric the closer one wins. A branched ridge network is handled one branch at a time:
    the best pair crosses the branch whose removal gives back the most length.

    Args:
        geometry: rest-geometry look-ups.
        vertices: (N, 3) estimated mesh.
        wrinkle: the wrinkle to flatten.
        config: margins and pull limits.
        avoid: pairs already tried, as the two grasps' (2,) template positions; a pair whose
            ends both lie within ``retry_distance`` of a tried pair's (either order) is skipped.

    Returns:
        The two vertex indices, or None when no pair spans the wrinkle with enough excess.
    """
    vertices = np.asarray(vertices, dtype=float)
    candidates = np.flatnonzero(grasp_candidates(geometry, vertices, config))
    first, second = np.triu_indices(len(candidates), 1)
    return _best_pair(
        geometry,
        vertices,
        candidates[first],
        candidates[second],
        config,
        avoid,
        min_excess=max(config.min_pull, config.excess_per_height * wrinkle.peak_height),
        crossing=vertices[wrinkle.vertices, :2],
    )


def restore_grasps(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    wrinkle: Wrinkle,
    config: ExpertConfig,
    avoid: Sequence[tuple[np.ndarray, np.ndarray]] = (),
) -> tuple[int, int, np.ndarray] | None:
    """A displaced piece of a wrinkle to carry back, and an anchor on the flat body.

    Where no flat pair spans a wrinkle (a rolled edge, a flap folded over, a crumpled corner),
    the flat body still says where each piece belongs: the rest template placed by the body's
    pose (:func:`~control.policies.wrinkles.body_pose`). The grasp is the wrinkle's vertex
    farthest from where it belongs among those a pad pressed on them would hold (the top layer
    there, see :func:`control.grasp_span.grasped_vertex`) and within reach; the anchor is a grasp
    candidate on the body (within ``retry_distance`` of its place) behind the grasp as seen
    along the move: the move must lengthen the anchor distance by at least half its length (it
    pulls the fabric between them straight, never pushes it together) and not beyond the rest
    distance.

    Returns:
        ``(anchor, grasp, move)``: two vertex indices and the grasp's (2,) planar move (at most
        ``max_pull`` long), or None.
    """
    vertices = np.asarray(vertices, dtype=float)
    xy = vertices[:, :2]
    rotation, translation = body_pose(geometry, vertices, config.height_tolerance)
    home = geometry.template.vertices[:, :2] @ rotation.T + translation
    offset = home - xy
    pieces = wrinkle.vertices
    inset = 0.5 * config.max_pull
    lower, upper = config.workspace_lower + inset, config.workspace_upper - inset
    held = np.array([grasped_vertex(vertices, point, 0.02, 0.003) for point in xy[pieces]])
    ok = (held == pieces) & np.all((xy[pieces] >= lower) & (xy[pieces] <= upper), axis=1)
    ok &= np.all((home[pieces] >= lower) & (home[pieces] <= upper), axis=1)
    anchors = np.flatnonzero(
        grasp_candidates(geometry, vertices, config)
        & (np.linalg.norm(offset, axis=1) <= config.retry_distance)
    )
    rest_xy = geometry.template.vertices[:, :2]
    for grasp in pieces[ok][np.argsort(-np.linalg.norm(offset[pieces[ok]], axis=1))]:
        move = offset[grasp]
        length = float(np.linalg.norm(move))
        if length < config.min_pull:
            return None
        move = move * min(1.0, config.max_pull / length)
        lever = xy[grasp] - xy[anchors]
        distance = np.linalg.norm(lever, axis=1)
        after = np.linalg.norm(xy[grasp] + move - xy[anchors], axis=1)
        rest = geometry.rest_distances[grasp, anchors]
        fits = (distance >= config.min_grasp_separation) & (rest <= config.max_grasp_separation)
        # the carry pulls away from the anchor (never pushes fabric together) and at most
        # straightens the fabric between them
        fits &= (after - distance >= 0.5 * np.linalg.norm(move)) & (after <= rest + 0.005)
        for tried_a, tried_b in avoid:
            fits &= ~(
                (np.linalg.norm(rest_xy[anchors] - tried_a, axis=1) < config.retry_distance)
                & (np.linalg.norm(rest_xy[grasp] - tried_b) < config.retry_distance)
            )
        if not np.any(fits):
            continue
        behind = (lever @ move) / np.maximum(distance, 1e-12) / np.linalg.norm(move)
        score = np.where(fits, behind - config.separation_cost * distance, -np.inf)
        return int(anchors[np.argmax(score)]), int(grasp), move
    return None


def _best_pair(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    config: ExpertConfig,
    avoid: Sequence[tuple[np.ndarray, np.ndarray]],
    min_excess: float,
    crossing: np.ndarray | None = None,
) -> tuple[int, int] | None:
    """The pair ``(a[k], b[k])`` with the largest excess length less the separation cost.

    Pairs with less than ``min_excess`` excess, outside the separation limits, near a tried pair
    or (given ``crossing`` points) whose segment passes no nearer than ``crossing_tolerance`` to
    any of them are left out.
    """
    if len(a) == 0:
        return None
    xy = vertices[:, :2]
    now = np.linalg.norm(xy[a] - xy[b], axis=1)
    rest = geometry.rest_distances[a, b]
    excess = rest - now
    keep = (
        (now >= config.min_grasp_separation)
        & (rest <= config.max_grasp_separation)
        & (excess >= min_excess)
    )
    a, b, now, excess = a[keep], b[keep], now[keep], excess[keep]
    if len(a) == 0:
        return None
    keep = np.ones(len(a), dtype=bool)
    if crossing is not None:
        keep = _segment_distance(xy[a], xy[b], crossing) <= config.crossing_tolerance
    rest_xy = geometry.template.vertices[:, :2]
    for tried_a, tried_b in avoid:
        for one, other in ((tried_a, tried_b), (tried_b, tried_a)):
            near = (np.linalg.norm(rest_xy[a] - one, axis=1) < config.retry_distance) & (
                np.linalg.norm(rest_xy[b] - other, axis=1) < config.retry_distance
            )
            keep &= ~near
    if not np.any(keep):
        return None
    score = np.minimum(excess, config.max_pull) - config.separation_cost * now
    score[~keep] = -np.inf
    best = int(np.argmax(score))
    return int(a[best]), int(b[best])


def grasp_candidates(
    geometry: PanelGeometry, vertices: np.ndarray, config: ExpertConfig
) -> np.ndarray:
    """Mask of vertices a pad may press for a pull: flat, inside the rim, clear and in reach.

    A pad's disc must not land on raised fabric, so a candidate keeps ``grasp_margin`` from
    every raised vertex; it also stays ``max_pull / 2 + edge_margin`` inside the pads' workspace
    so the pull cannot leave it.
    """
    vertices = np.asarray(vertices, dtype=float)
    xy = vertices[:, :2]
    mask = flat_vertices(geometry, vertices, config.height_tolerance, config.edge_margin)
    raised = xy[vertices[:, 2] > config.height_tolerance]
    if len(raised):
        clearance = np.min(np.linalg.norm(xy[:, None, :] - raised[None, :, :], axis=2), axis=1)
        mask &= clearance >= config.grasp_margin
    lower, upper = config.workspace_lower, config.workspace_upper
    inset = 0.5 * config.max_pull
    mask &= np.all((xy >= lower + inset) & (xy <= upper - inset), axis=1)
    return mask


def _segment_distance(start: np.ndarray, end: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(P,) distance from each segment ``start[p]``–``end[p]`` to the nearest of ``points``."""
    direction = end - start
    length2 = np.maximum(np.sum(direction**2, axis=1), 1e-12)
    offset = points[None, :, :] - start[:, None, :]
    t = np.clip(np.einsum("pmk,pk->pm", offset, direction) / length2[:, None], 0.0, 1.0)
    nearest = start[:, None, :] + t[..., None] * direction[:, None, :]
    return np.min(np.linalg.norm(points[None, :, :] - nearest, axis=2), axis=1)


def plan_flatten(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    wrinkle: Wrinkle,
    arms: DualArmState,
    config: ExpertConfig,
    avoid: Sequence[tuple[np.ndarray, np.ndarray]] = (),
) -> PadScript | None:
    """Grasp both sides of a wrinkle and pull them apart by the missing length, then release."""
    grasps = flatten_grasps(geometry, vertices, wrinkle, config, avoid)
    if grasps is None:
        return None
    a, b = grasps
    missing = excess_length(geometry, vertices, a, b)
    pull = float(np.clip(missing + config.pull_overshoot, 0.0, config.max_pull))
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


def plan_restore(
    geometry: PanelGeometry,
    vertices: np.ndarray,
    wrinkle: Wrinkle,
    arms: DualArmState,
    config: ExpertConfig,
    avoid: Sequence[tuple[np.ndarray, np.ndarray]] = (),
) -> PadScript | None:
    """Hold the flat body with one pad and carry a displaced piece back with the other."""
    grasps = restore_grasps(geometry, vertices, wrinkle, config, avoid)
    if grasps is None:
        return None
    anchor, grasp, move = grasps
    xy = np.asarray(vertices, dtype=float)[:, :2]
    points = assign_arms(xy[[anchor, grasp]], arms)
    moving = int(np.argmin(np.linalg.norm(points - xy[grasp], axis=1)))
    displacements = np.zeros((2, 2))
    displacements[moving] = move
    length = float(np.linalg.norm(move))
    return PadScript(
        points,
        straight_pull(points, displacements),
        drag_duration=length / config.motion.drag_speed,
        config=config.motion,
        label=f"restore {1000 * wrinkle.peak_height:.0f} mm wrinkle, carry {1000 * length:.0f} mm",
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
