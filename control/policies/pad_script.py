"""The motion every expert primitive is made of: lift, move in the air, press, drag, release.

A :class:`PadScript` turns two grasp points and a drag path into a stream of 20 Hz joint
actions ``a_t``. Pads move only while lifted, press only where they are meant to grasp (no
dragging while descending), drag only once both press with the grasp force, and lift before the
next primitive. It reads only the arms' own state ``m_t``.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hardware.interfaces import ArmCommand, DualArmCommand, DualArmState

PadPath = Callable[[float], tuple[np.ndarray, float]]
"""``s ∈ [0, 1] -> ((2, 2) pad xy positions, yaw offset)`` along a drag."""


@dataclass(frozen=True)
class PadMotionConfig:
    """Speeds, forces and tolerances of scripted pad motion.

    Attributes:
        press_force: pressing force ``F_z^d`` while grasping, N.
        grasp_force: measured ``F_z`` both pads must reach before dragging, N.
        lifted_force: a pad with ``F_z`` below this has let go, N.
        lifted_height: a pad above this height (pad z, m) is in the air.
        air_speed: planar speed limit in the air, m/s.
        drag_speed: planar speed of the pads while dragging fabric, m/s.
        position_gain: proportional gain on pad position error, 1/s.
        position_tolerance: pads closer than this to their goal have arrived, m.
        stage_timeout: a stage that lasts longer than this gives up, s.
        max_drag_lag: a drag ends (and the pads release) once a pad trails its path by more
            than this, m: the fabric (or the safety filter's grasp span) holds it back, and
            pushing on would drag the other pad and the panel with it.
    """

    press_force: float = 4.0
    grasp_force: float = 2.5
    lifted_force: float = 0.3
    lifted_height: float = 0.01
    air_speed: float = 0.15
    drag_speed: float = 0.05
    position_gain: float = 4.0
    position_tolerance: float = 0.004
    stage_timeout: float = 8.0
    max_drag_lag: float = 0.02

    def __post_init__(self) -> None:
        positive = (
            "press_force", "grasp_force", "lifted_force", "lifted_height", "air_speed",
            "drag_speed", "position_gain", "position_tolerance", "stage_timeout", "max_drag_lag",
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if self.grasp_force >= self.press_force:
            raise ValueError(
                f"grasp_force ({self.grasp_force} N) must be below "
                f"press_force ({self.press_force} N)"
            )
        if self.lifted_force >= self.grasp_force:
            raise ValueError(
                f"lifted_force ({self.lifted_force} N) must be below "
                f"grasp_force ({self.grasp_force} N)"
            )


class Stage(enum.Enum):
    """Where a :class:`PadScript` is."""

    LIFT = "lift"
    MOVE = "move in air"
    PRESS = "press"
    DRAG = "drag"
    RELEASE = "release"
    DONE = "done"
    FAILED = "failed"


class PadScript:
    """Lift, move both pads in the air to their grasp points, press, drag along a path, release.

    Args:
        grasps: (2, 2) xy grasp points of the left and right pad, m.
        path: the drag, ``path(0)`` at the grasp points.
        drag_duration: how long the drag takes, s.
        config: speeds, forces and tolerances.
        label: what the script does, for feedback.
    """

    def __init__(
        self,
        grasps: np.ndarray,
        path: PadPath,
        drag_duration: float,
        config: PadMotionConfig,
        label: str,
    ) -> None:
        self.grasps = np.asarray(grasps, dtype=float).reshape(2, 2)
        self.path = path
        self.drag_duration = max(float(drag_duration), 0.05)
        self.config = config
        self.label = label
        self.stage = Stage.LIFT
        self.failure = ""
        self._stage_time = 0.0
        self._progress = 0.0

    def displaced(self, offsets: np.ndarray) -> PadScript:
        """This script with each pad's grasp point and drag path moved by its planar offset.

        A grasp displaced from the chosen point: the pads land ``offsets`` off the planned grasp
        points and drag along the planned path shifted with them. Call it before the first step.

        Args:
            offsets: (2, 2) xy offsets of the left and right pad, m.
        """
        shift = np.asarray(offsets, dtype=float).reshape(2, 2)
        path = self.path

        def shifted(s: float) -> tuple[np.ndarray, float]:
            points, yaw = path(s)
            return points + shift, yaw

        return PadScript(self.grasps + shift, shifted, self.drag_duration, self.config, self.label)

    @property
    def finished(self) -> bool:
        """Whether the script is done or has given up."""
        return self.stage in (Stage.DONE, Stage.FAILED)

    def step(self, arms: DualArmState, dt: float) -> DualArmCommand:
        """The joint action for this tick; advances the stage when its goal is met."""
        self._stage_time += dt
        if not self.finished and self._stage_time > self.config.stage_timeout:
            self.failure = f"{self.stage.value} timed out after {self.config.stage_timeout:.0f} s"
            self.stage = Stage.FAILED
        pads = np.array([arms.left.position, arms.right.position])
        forces = np.array([arms.left.fz, arms.right.fz])
        handler = {
            Stage.LIFT: self._lift,
            Stage.MOVE: self._move,
            Stage.PRESS: self._press,
            Stage.DRAG: self._drag,
            Stage.RELEASE: self._release,
        }.get(self.stage)
        if handler is None:
            return _hold(0.0)
        return handler(pads, forces, dt)

    def _advance(self, stage: Stage) -> None:
        self.stage = stage
        self._stage_time = 0.0

    def _lifted(self, pads: np.ndarray, forces: np.ndarray) -> bool:
        cfg = self.config
        return bool(np.all(forces < cfg.lifted_force) and np.all(pads[:, 2] > cfg.lifted_height))

    def _lift(self, pads, forces, dt) -> DualArmCommand:
        if self._lifted(pads, forces):
            self._advance(Stage.MOVE)
            return self._move(pads, forces, dt)
        return _hold(0.0)

    def _move(self, pads, forces, dt) -> DualArmCommand:
        cfg = self.config
        error = self.grasps - pads[:, :2]
        if np.all(np.linalg.norm(error, axis=1) < cfg.position_tolerance):
            self._advance(Stage.PRESS)
            return self._press(pads, forces, dt)
        velocity = _saturate(cfg.position_gain * error, cfg.air_speed)
        return _command(velocity, np.zeros(2), 0.0)

    def _press(self, pads, forces, dt) -> DualArmCommand:
        cfg = self.config
        if np.all(forces >= cfg.grasp_force):
            self._advance(Stage.DRAG)
            return self._drag(pads, forces, dt)
        return _hold(cfg.press_force)

    def _drag(self, pads, forces, dt) -> DualArmCommand:
        cfg = self.config
        self._progress = min(1.0, self._progress + dt / self.drag_duration)
        goal, yaw = self.path(self._progress)
        ahead, yaw_ahead = self.path(min(1.0, self._progress + dt / self.drag_duration))
        feedforward = (ahead - goal) / dt
        velocity = feedforward + cfg.position_gain * (goal - pads[:, :2])
        velocity = _saturate(velocity, 2.0 * cfg.drag_speed)
        lag = np.linalg.norm(goal - pads[:, :2], axis=1)
        arrived = np.all(lag < cfg.position_tolerance)
        held_back = np.any(lag > cfg.max_drag_lag)
        if held_back or (
            self._progress >= 1.0 and (arrived or self._stage_time > self.drag_duration + 2.0)
        ):
            self._advance(Stage.RELEASE)
            return self._release(pads, forces, dt)
        yaw_rate = np.full(2, (yaw_ahead - yaw) / dt)
        return _command(velocity, yaw_rate, cfg.press_force)

    def _release(self, pads, forces, dt) -> DualArmCommand:
        if self._lifted(pads, forces):
            self._advance(Stage.DONE)
        return _hold(0.0)


def _saturate(velocity: np.ndarray, limit: float) -> np.ndarray:
    speed = np.linalg.norm(velocity, axis=1, keepdims=True)
    return velocity * np.minimum(1.0, limit / np.maximum(speed, 1e-12))


def _command(velocity: np.ndarray, yaw_rate: np.ndarray, force: float) -> DualArmCommand:
    return DualArmCommand(
        ArmCommand(velocity[0, 0], velocity[0, 1], yaw_rate[0], force),
        ArmCommand(velocity[1, 0], velocity[1, 1], yaw_rate[1], force),
    )


def _hold(force: float) -> DualArmCommand:
    return DualArmCommand(ArmCommand(fz=force), ArmCommand(fz=force))


def straight_pull(grasps: np.ndarray, displacements: np.ndarray) -> PadPath:
    """Both pads move in straight lines by their (2, 2) displacements."""
    start = np.asarray(grasps, dtype=float).reshape(2, 2)
    moves = np.asarray(displacements, dtype=float).reshape(2, 2)
    return lambda s: (start + s * moves, 0.0)


def rigid_motion(
    grasps: np.ndarray, pivot: np.ndarray, translation: np.ndarray, rotation: float
) -> PadPath:
    """Pads carried by one rigid motion: rotate by ``rotation`` about ``pivot``, then translate."""
    start = np.asarray(grasps, dtype=float).reshape(2, 2)
    pivot = np.asarray(pivot, dtype=float).reshape(2)
    shift = np.asarray(translation, dtype=float).reshape(2)

    def path(s: float) -> tuple[np.ndarray, float]:
        c, n = np.cos(s * rotation), np.sin(s * rotation)
        turned = (start - pivot) @ np.array([[c, n], [-n, c]])
        return pivot + turned + s * shift, s * rotation

    return path
