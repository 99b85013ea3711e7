"""Handoff geometry: where both pads grasp the flat panel, and how pads get somewhere safely.

Grasp points (:func:`choose_grasp_points`). The visual-servoing law moves the panel rigidly with
the two pads, so the pads should hold it far apart (a long lever for the yaw) and well inside
its outline (a pad at the edge drags the fabric instead of holding it). Among the vertices at
least ``margin_m`` inside the projected outline and inside the reachable workspace, the two
farthest apart are chosen (the panel's longest interior chord, which for a compact panel runs
along its principal axis through its middle), and assigned to the arms so that the pads travel
least. A largest-spread (PCA) axis is not used: for a panel as wide as it is long (the T-shirt
panel with its sleeves) that axis is ill-defined.

Pad transfer (:func:`pad_transfer`). A pad never slides across the fabric while it moves to a
new place: pads that touch it lift first, move in the air with a saturated proportional law, and
(optionally) press once both are above their goals.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from hardware.interfaces import ArmCommand, DualArmCommand, DualArmState
from perception.metrics import footprint


class GraspPointError(ValueError):
    """No two grasp points satisfy the constraints."""


@dataclass(frozen=True)
class GraspPointConfig:
    """Constraints on the two handoff grasp points.

    Attributes:
        margin_m: smallest distance of a grasp point inside the panel's projected outline, m.
        min_separation_m: smallest distance between the two grasp points, m.
        workspace: ``(x_min, x_max, y_min, y_max)`` both pads can reach in Σw, m; None: all.
    """

    margin_m: float = 0.05
    min_separation_m: float = 0.15
    workspace: tuple[float, float, float, float] | None = field(
        default=None,
        metadata={"derived_from": "controller.safety (table ∩ camera_view less workspace_margin)"},
    )

    def __post_init__(self) -> None:
        for name in ("margin_m", "min_separation_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if self.workspace is not None:
            x_min, x_max, y_min, y_max = self.workspace
            if not (x_min < x_max and y_min < y_max):
                raise ValueError(
                    f"workspace must have x_min < x_max and y_min < y_max, got {self.workspace}"
                )


@dataclass(frozen=True)
class GraspPoints:
    """The chosen grasp points in Σw.

    Attributes:
        left: (2,) xy of the left pad's grasp point, m.
        right: (2,) xy of the right pad's grasp point, m.
    """

    left: np.ndarray
    right: np.ndarray

    @property
    def separation(self) -> float:
        """Distance between the two points, m."""
        return float(np.linalg.norm(self.right - self.left))

    def as_array(self) -> np.ndarray:
        """(2, 2) rows left, right."""
        return np.stack([self.left, self.right])


def choose_grasp_points(
    vertices: np.ndarray,
    faces: np.ndarray,
    pads_xy: np.ndarray,
    config: GraspPointConfig | None = None,
    avoid: np.ndarray | None = None,
    avoid_radius_m: float = 0.0,
) -> GraspPoints:
    """The two qualifying vertices farthest apart, inside the panel by a margin.

    Args:
        vertices: (N, 3) current (flat) mesh in Σw, m.
        faces: (F, 3) the template's faces.
        pads_xy: (2, 2) current xy of the left and right pads, m; decides which pad takes which
            end.
        config: the constraints.
        avoid: (M, 2) points the grasp points must keep away from (earlier grasps that failed),
            m; None: none.
        avoid_radius_m: how far from each point of ``avoid`` a grasp point must lie, m.

    Returns:
        The grasp points.

    Raises:
        GraspPointError: when fewer than two vertices qualify or the extremes are closer than
            ``min_separation_m``.
    """
    cfg = config or GraspPointConfig()
    xy = np.asarray(vertices, dtype=float)[:, :2]
    pads_xy = np.asarray(pads_xy, dtype=float).reshape(2, 2)
    inner = shapely.buffer(footprint(vertices, faces), -cfg.margin_m)
    candidate = shapely.contains_xy(inner, xy[:, 0], xy[:, 1])
    if cfg.workspace is not None:
        x_min, x_max, y_min, y_max = cfg.workspace
        candidate &= (xy[:, 0] >= x_min) & (xy[:, 0] <= x_max)
        candidate &= (xy[:, 1] >= y_min) & (xy[:, 1] <= y_max)
    where = "inside the panel and in the workspace"
    if avoid is not None and len(avoid):
        avoid = np.asarray(avoid, dtype=float).reshape(-1, 2)
        gaps = np.linalg.norm(xy[:, None, :] - avoid[None, :, :], axis=2)
        candidate &= gaps.min(axis=1) >= avoid_radius_m
        where += f", {avoid_radius_m} m from the {len(avoid)} points to avoid"
    index = np.flatnonzero(candidate)
    if len(index) < 2:
        raise GraspPointError(f"only {len(index)} vertices lie {cfg.margin_m} m {where}")
    points = xy[index]
    distances = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    i, j = np.unravel_index(np.argmax(distances), distances.shape)
    first, last, separation = points[i], points[j], float(distances[i, j])
    if separation < cfg.min_separation_m:
        raise GraspPointError(
            f"the grasp points are {separation:.3f} m apart, less than {cfg.min_separation_m} m"
        )
    straight = np.linalg.norm(pads_xy - [first, last], axis=1).sum()
    swapped = np.linalg.norm(pads_xy - [last, first], axis=1).sum()
    return GraspPoints(first, last) if straight <= swapped else GraspPoints(last, first)


@dataclass(frozen=True)
class PadTransferConfig:
    """How pads lift, move in the air and press.

    Attributes:
        gain: proportional gain of the planar approach, 1/s.
        max_speed: largest planar pad speed, m/s.
        position_tolerance_m: distance to its goal at which a pad has arrived, m; a pad that
            presses keeps counting as arrived up to twice this distance.
        contact_force_n: F_z above which a pad touches the fabric, N.
        press_force_n: desired pressing force once both pads have arrived, N.
    """

    gain: float = 2.0
    max_speed: float = 0.08
    position_tolerance_m: float = 0.005
    contact_force_n: float = 0.5
    press_force_n: float = 4.0

    def __post_init__(self) -> None:
        for name in ("gain", "max_speed", "position_tolerance_m", "contact_force_n"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not self.press_force_n > self.contact_force_n:
            raise ValueError(
                f"press_force_n ({self.press_force_n}) must exceed contact_force_n "
                f"({self.contact_force_n})"
            )


@dataclass(frozen=True)
class PadTransfer:
    """One step of :func:`pad_transfer`.

    Attributes:
        command: the requested dual-arm command.
        stage: ``"lift"`` (a pad touches the fabric and lifts in place), ``"move"`` (in the
            air towards the goals), ``"press"`` (both arrived, pressing) or ``"arrived"`` (both
            arrived, hovering).
        distances: (2,) distance of each pad to its goal, m.
    """

    command: DualArmCommand
    stage: str
    distances: np.ndarray


def pad_transfer(
    state: DualArmState, goals_xy: np.ndarray, config: PadTransferConfig, press: bool
) -> PadTransfer:
    """The command that brings both pads to ``goals_xy`` without dragging the fabric.

    Args:
        state: current state of both arms.
        goals_xy: (2, 2) goal xy of the left and right pads, m.
        config: gains, tolerances and forces.
        press: whether the pads press on arrival (a grasp) or hover (going home).

    Returns:
        The command, the stage and the distances.
    """
    goals_xy = np.asarray(goals_xy, dtype=float).reshape(2, 2)
    pads = np.stack([state.left.position[:2], state.right.position[:2]])
    offsets = goals_xy - pads
    distances = np.linalg.norm(offsets, axis=1)
    touching = np.array([state.left.fz, state.right.fz]) > config.contact_force_n
    tolerance = np.where(touching & press, 2.0, 1.0) * config.position_tolerance_m
    if np.all(distances <= tolerance):
        force = config.press_force_n if press else 0.0
        stage = "press" if press else "arrived"
        return PadTransfer(_command(np.zeros((2, 2)), force), stage, distances)
    if np.any(touching):
        return PadTransfer(_command(np.zeros((2, 2)), 0.0), "lift", distances)
    velocities = config.gain * offsets
    speeds = np.linalg.norm(velocities, axis=1, keepdims=True)
    velocities *= np.minimum(1.0, config.max_speed / np.maximum(speeds, 1e-12))
    return PadTransfer(_command(velocities, 0.0), "move", distances)


def _command(velocities: np.ndarray, force: float) -> DualArmCommand:
    left = ArmCommand(velocities[0, 0], velocities[0, 1], 0.0, force)
    right = ArmCommand(velocities[1, 0], velocities[1, 1], 0.0, force)
    return DualArmCommand(left, right)
