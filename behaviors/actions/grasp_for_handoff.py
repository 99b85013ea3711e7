"""Leaf ``GraspForHandoff``: choose two grasp points on the flat panel and press on them."""

from __future__ import annotations

import math

import numpy as np
import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import CommandingLeaf
from behaviors.config import HandoffConfig
from control.grasp_points import (
    GraspPointConfig,
    GraspPointError,
    PadTransfer,
    PadTransferConfig,
    choose_grasp_points,
    pad_transfer,
)

Status = py_trees.common.Status

_STAGES = ("lift", "move", "press")  # the order in which a grasp attempt progresses


class GraspForHandoff(CommandingLeaf):
    """Hand the flat, roughly aligned panel over to visual servoing, in bounded attempts.

    On entry it chooses two grasp points (:func:`~control.grasp_points.choose_grasp_points`)
    on the current estimate; then pads touching the fabric lift, both move in the air above
    their points and press there. RUNNING while it does so and while it holds the grasp (the
    servo phase takes over once ``AreBothArmsGrasping`` holds). An attempt that stops making
    progress (:class:`~behaviors.config.HandoffConfig`) is given up and the next one grasps
    distinct points; after the last attempt, or once the handoff has run ``max_total_s`` in all
    over any number of entries without handing over to servoing (its guards ending it again and
    again), the handoff gives up: FAILURE, and FAILURE again for a pause, which leaves the
    coarse phase in charge. Each give-up is appended to
    ``/episode/stalls`` with its reason (pads that did not reach their points, motion the
    safety filter held back, pads pressing without a grasp, pads slipping off). FAILURE too
    when no grasp points qualify. Safe on stop: hold (a pressing pad keeps the panel where it
    is).

    Blackboard: reads ``/time/now``, ``/time/tick``, ``/arms/state``, ``/fabric/estimate``,
    ``/command/sent``, ``/episode/phase``, ``/episode/stalls``; writes ``/command/request``,
    ``/handoff/grasp_points``, ``/episode/stalls``.

    Setup keyword arguments:
        template: the :class:`~perception.template.TemplateMesh` (its faces give the outline).

    Args:
        grasp_points: constraints on the grasp points.
        transfer: how the pads lift, move and press.
        handoff: when an attempt and the handoff give up.
        name: the node's name.
    """

    def __init__(
        self,
        grasp_points: GraspPointConfig,
        transfer: PadTransferConfig,
        handoff: HandoffConfig | None = None,
        name: str = "GraspForHandoff",
    ) -> None:
        super().__init__(
            name,
            "handoff",
            reads=(keys.TIME, keys.TICK, keys.ESTIMATE, keys.SENT, keys.PHASE, keys.STALLS),
            writes=(keys.GRASPS, keys.STALLS),
        )
        self.grasp_config = grasp_points
        self.transfer = transfer
        self.handoff = handoff or HandoffConfig()
        self.faces: np.ndarray | None = None
        self.grasps: np.ndarray | None = None
        self.tried: list[np.ndarray] = []
        self.paused_until = -math.inf
        self.spent_s = 0.0
        self.entries = 0
        self._last: tuple[int, float] | None = None
        self._attempt = _Attempt(0.0)
        self._step: PadTransfer | None = None

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.faces = kwargs["template"].faces
        self._forget()
        keys.write(self.blackboard, keys.STALLS, ())

    def initialise(self) -> None:  # noqa: D102
        self.grasps = None
        self.tried = []

    def update(self) -> Status:  # noqa: D102
        bb = self.blackboard
        now, tick = keys.read(bb, keys.TIME), keys.read(bb, keys.TICK)
        if tick == 0 or keys.read(bb, keys.PHASE) in ("servo", "done"):
            self._forget()  # a new target, or the last handoff handed over: a fresh budget
        if now < self.paused_until:
            self.feedback_message = f"paused after failed grasps until t={self.paused_until:.1f} s"
            return Status.FAILURE
        self._account(now, tick)
        if self.spent_s >= self.handoff.max_total_s:
            return self._give_up(
                now,
                f"{self.spent_s:.0f} s in the handoff over {self.entries} entries without a "
                f"grasp (its guards ended it {self.entries - 1} times)",
            )
        arms = keys.read(bb, keys.ARMS)
        if self.grasps is not None and self._attempt.expired(now, self.handoff):
            reason = self._diagnosis(arms)
            self.tried.append(self.grasps)
            self.grasps = None
            if len(self.tried) >= self.handoff.max_attempts:
                return self._give_up(
                    now, f"{len(self.tried)} grasp attempts failed, the last: {reason}"
                )
        if self.grasps is None:
            try:
                self._begin_attempt(now, arms)
            except GraspPointError as error:
                if self.tried:
                    return self._give_up(now, f"no distinct grasp points left: {error}")
                self.feedback_message = f"no grasp points: {error}"
                return Status.FAILURE
        step = pad_transfer(arms, self.grasps, self.transfer, press=True)
        self._attempt.observe(now, step, self.transfer.position_tolerance_m)
        self._step = step
        self.request(step.command)
        self.feedback_message = (
            f"attempt {len(self.tried) + 1}, {step.stage}: pads "
            f"{step.distances[0] * 1e3:.0f}/{step.distances[1] * 1e3:.0f} mm "
            f"from the grasp points, F_z=({arms.left.fz:.1f}, {arms.right.fz:.1f}) N"
        )
        return Status.RUNNING

    def _forget(self) -> None:
        self.paused_until = -math.inf
        self.spent_s, self.entries, self._last = 0.0, 0, None

    def _account(self, now: float, tick: int) -> None:
        """Add the time since this leaf's previous tick to the budget, or count a new entry."""
        if self._last is not None and tick == self._last[0] + 1:
            self.spent_s += now - self._last[1]
        else:
            self.entries += 1
        self._last = (tick, now)

    def _begin_attempt(self, now: float, arms) -> None:
        estimate = keys.read(self.blackboard, keys.ESTIMATE)
        pads = np.stack([arms.left.position[:2], arms.right.position[:2]])
        avoid = np.concatenate(self.tried) if self.tried else None
        points = choose_grasp_points(
            estimate.vertices, self.faces, pads, self.grasp_config, avoid, self.handoff.distinct_m
        )
        self.grasps = points.as_array()
        keys.write(self.blackboard, keys.GRASPS, self.grasps)
        self._attempt = _Attempt(now)

    def _give_up(self, now: float, reason: str) -> Status:
        self._forget()
        self.grasps, self.tried = None, []
        self.paused_until = now + self.handoff.pause_s
        message = f"t={now:.1f} s handoff: {reason}"
        stalls = keys.read(self.blackboard, keys.STALLS, ())
        keys.write(self.blackboard, keys.STALLS, (*stalls, message))
        self.feedback_message = f"gave up, coarse phase for {self.handoff.pause_s:.0f} s: {reason}"
        return Status.FAILURE

    def _diagnosis(self, arms) -> str:
        step = self._step
        where = (
            f"pads {step.distances[0] * 1e3:.0f}/{step.distances[1] * 1e3:.0f} mm from their points"
        )
        forces = f"F_z=({arms.left.fz:.1f}, {arms.right.fz:.1f}) N"
        if self._attempt.slips:
            return f"the pads slipped off their points {self._attempt.slips} times ({where})"
        if step.stage == "press":
            return f"pressing on the points without a grasp, {forces}"
        if step.stage == "lift":
            return f"a pad did not lift off the fabric, {forces}"
        requested = _planar_speed(self.last_request)
        sent = _planar_speed(keys.read(self.blackboard, keys.SENT))
        if requested > 0 and sent < 0.5 * requested:
            share = f"{sent / requested:.0%} of the requested speed"
            return f"the safety filter held the motion back ({share}; {where})"
        return f"the pads stopped short ({where})"


def _planar_speed(command) -> float:
    if command is None:
        return 0.0
    return float(
        np.hypot(command.left.vx, command.left.vy) + np.hypot(command.right.vx, command.right.vy)
    )


class _Attempt:
    """Progress of one grasp attempt: the closest the pads came, the furthest stage, slips.

    Args:
        started: when the attempt began, s.
    """

    def __init__(self, started: float) -> None:
        self.started = started
        self.progress_at = started
        self.closest = math.inf
        self.furthest_stage = -1
        self.slips = 0
        self._stage = -1

    def observe(self, now: float, step: PadTransfer, tolerance_m: float) -> None:
        """Record this tick's transfer step; coming closer or reaching a new stage is progress."""
        stage = _STAGES.index(step.stage)
        if self._stage == _STAGES.index("press") and stage < self._stage:
            self.slips += 1
        self._stage = stage
        distance = float(step.distances.max())
        if distance < self.closest - tolerance_m or stage > self.furthest_stage:
            self.progress_at = now
            self.closest = min(self.closest, distance)
            self.furthest_stage = max(self.furthest_stage, stage)

    def expired(self, now: float, config: HandoffConfig) -> bool:
        """Whether the attempt has made no progress for too long, or has simply taken too long."""
        return (
            now - self.progress_at >= config.no_progress_s
            or now - self.started >= config.attempt_timeout_s
        )
