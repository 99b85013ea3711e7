"""Safety filter: the dual-arm command closest to the requested one that keeps every limit.

Every control tick a small QP (casadi ``conic``, built once) is solved over the planar twists
``u = (v_xL, v_yL, ω_L, v_xR, v_yR, ω_R)`` of both pads:

    min_u  (u - u_req)ᵀ W (u - u_req)
    s.t.   |u_k| ≤ speed limit                                   (per axis)
           |u_k - u_prev,k| ≤ acceleration limit · Δt            (per axis, against the last output)
           pad i stays in the workspace                          (per axis)
           d_min ≤ distance between the pads                     (one linear row)
           d_ref - compression ≤ distance ≤ d_ref + stretch      (same row, while both grasp)

with ``W = diag(1, 1, w_ω, 1, 1, w_ω)`` and ``Δt`` the control period. The workspace is the
intersection of the table rectangle and the camera's field of view on the table, shrunk by a
margin. ``d_ref`` is the pad distance when both pads started to grasp (both measured ``F_z`` at
least the grasp force); it is forgotten when either lets go.

Position limits become velocity bounds by a braking rule: towards a boundary at distance ``s``
the speed is at most ``B(s) = sqrt((a t_r)² + 2 a s) - a t_r``, the largest speed from which the
acceleration limit ``a`` still stops the pad in time after a reaction time ``t_r``; with
``t_r >= Δt`` a feasible tick leaves the next one feasible. ``B(s) = 0`` for ``s <= 0``: a pad
(or pad pair) already past a limit may move back but not further out.

The distance row is the first-order rate of the pad distance ``d``, ``ḋ ≈ n · (v_R - v_L)``
with ``n`` the unit vector from the left to the right pad. It is conservative for the lower
bounds (after a tick of the commanded twists the true distance is never below its linear
prediction); above it, the true distance exceeds the prediction by at most
``|Δv_⊥ Δt|² / (2 d)``, a fraction of a millimetre at the default limits.

All of this holds exactly for the commanded twists. The arms follow the smoothed profiles, which
lag the commands by about one tick plus the time ``a/j`` the smoother's jerk limit needs to build
up braking; the default ``t_r`` covers that lag, so along the profiles the pads stay inside the
workspace too. The pad distance can still dip slightly below its minimum when the pads swing
around each other, because the direction ``n`` turns during the lag (under 2 mm for random
requests up to three times the speed limits, see ``tests/control/test_controller.py``).

Desired forces pass through, clipped to ``[0, max_force]``. If the bounds contradict each other
or the solver fails, the filter returns a safe stop: zero twists while holding the (clipped)
requested forces, with the reason.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi
import numpy as np

from hardware.interfaces import ArmCommand, DualArmCommand, DualArmState

_AXES = ("left v_x", "left v_y", "left ω_z", "right v_x", "right v_y", "right ω_z")
_TOLERANCE = 1e-9
_QUIET = {"qpoases": {"printLevel": "none"}}


@dataclass(frozen=True)
class Rectangle:
    """An axis-aligned rectangle on the table, metres."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def __post_init__(self) -> None:
        if not np.all(np.isfinite([self.x_min, self.x_max, self.y_min, self.y_max])):
            raise ValueError(f"rectangle bounds must be finite, got {self}")
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError(f"rectangle needs x_min < x_max and y_min < y_max, got {self}")

    @property
    def lower(self) -> np.ndarray:
        """(2,) lower-left corner."""
        return np.array([self.x_min, self.y_min])

    @property
    def upper(self) -> np.ndarray:
        """(2,) upper-right corner."""
        return np.array([self.x_max, self.y_max])


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Limits of the safety filter (SI units).

    Attributes:
        table: the table top rectangle in Σw.
        camera_view: the camera's field of view on the table plane in Σw.
        workspace_margin: distance the pads keep from the workspace boundary, m.
        max_linear_speed: per-axis pad speed limit, m/s.
        max_angular_speed: yaw-rate limit, rad/s.
        max_linear_acceleration: per-axis acceleration limit between ticks, m/s².
        max_angular_acceleration: yaw acceleration limit between ticks, rad/s².
        max_force: largest desired pressing force passed on, N.
        min_pad_distance: smallest distance between the two pads, m.
        grasp_force: measured ``F_z`` at which a pad counts as grasping, N.
        max_grasp_stretch: largest increase of the pad distance while both grasp, m.
        max_grasp_compression: largest decrease of the pad distance while both grasp, m.
        control_period: time between ticks ``Δt``, s.
        reaction_time: delay ``t_r`` the braking rule allows before braking at the acceleration
            limit takes hold, s; at least one control period.
        angular_weight: weight ``w_ω`` of yaw-rate deviations against linear ones, m².
        solver: casadi conic plugin that solves the QP (``daqp``, a dual active-set solver, is
            exact on this small problem; ``qpoases`` gives the same solutions).
    """

    table: Rectangle = field(default_factory=lambda: Rectangle(-0.6, 0.6, -0.45, 0.45))
    camera_view: Rectangle = field(default_factory=lambda: Rectangle(-0.5, 0.5, -0.4, 0.4))
    workspace_margin: float = 0.03
    max_linear_speed: float = 0.1
    max_angular_speed: float = 0.5
    max_linear_acceleration: float = 0.5
    max_angular_acceleration: float = 2.5
    max_force: float = 15.0
    min_pad_distance: float = 0.12
    grasp_force: float = 2.0
    max_grasp_stretch: float = 0.005
    max_grasp_compression: float = 0.02
    control_period: float = field(default=0.05, metadata={"derived_from": "control_rate_hz"})
    reaction_time: float = 0.15
    angular_weight: float = 0.04
    solver: str = "daqp"

    def __post_init__(self) -> None:
        for name in (
            "max_linear_speed",
            "max_angular_speed",
            "max_linear_acceleration",
            "max_angular_acceleration",
            "max_force",
            "min_pad_distance",
            "grasp_force",
            "control_period",
            "reaction_time",
            "angular_weight",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        for name in ("workspace_margin", "max_grasp_stretch", "max_grasp_compression"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if self.reaction_time < self.control_period:
            raise ValueError(
                f"reaction_time ({self.reaction_time}) must be at least control_period "
                f"({self.control_period})"
            )
        lower = np.maximum(self.table.lower, self.camera_view.lower) + self.workspace_margin
        upper = np.minimum(self.table.upper, self.camera_view.upper) - self.workspace_margin
        if np.any(upper - lower <= self.min_pad_distance):
            raise ValueError(
                "workspace (table ∩ camera_view shrunk by workspace_margin) must be wider than "
                f"min_pad_distance on both axes, got {lower} to {upper}"
            )
        if not casadi.has_conic(self.solver):
            raise ValueError(f"solver {self.solver!r} is not an available casadi conic plugin")

    @property
    def visible_table(self) -> Rectangle:
        """The part of the table the camera sees: table ∩ camera view."""
        lower = np.maximum(self.table.lower, self.camera_view.lower)
        upper = np.minimum(self.table.upper, self.camera_view.upper)
        return Rectangle(lower[0], upper[0], lower[1], upper[1])

    @property
    def workspace(self) -> Rectangle:
        """Where the pads may be: :attr:`visible_table` shrunk by the margin."""
        view = self.visible_table
        lower, upper = view.lower + self.workspace_margin, view.upper - self.workspace_margin
        return Rectangle(lower[0], upper[0], lower[1], upper[1])

    @property
    def speed_limits(self) -> np.ndarray:
        """(6,) per-axis speed limits of ``u``."""
        return np.tile([self.max_linear_speed, self.max_linear_speed, self.max_angular_speed], 2)

    @property
    def step_limits(self) -> np.ndarray:
        """(6,) largest change of each component of ``u`` in one tick."""
        a, w = self.max_linear_acceleration, self.max_angular_acceleration
        return np.tile([a, a, w], 2) * self.control_period


@dataclass(frozen=True)
class SafetyFilterResult:
    """Outcome of one filter tick.

    Attributes:
        command: the safe dual-arm command.
        feasible: False when the filter fell back to a safe stop.
        modified: whether the command differs from the (force-clipped) request.
        reason: why the command is what it is, for logs and ``feedback_message``.
        grasping: whether both pads were grasping, so the grasp-distance band applied.
        solve_time_s: wall time of the QP solve, s (0 when none ran).
    """

    command: DualArmCommand
    feasible: bool
    modified: bool
    reason: str
    grasping: bool
    solve_time_s: float


def braking_speed(
    distance: np.ndarray | float, acceleration: float, reaction_time: float
) -> np.ndarray:
    """Largest speed towards a limit ``distance`` away that can still stop in time.

    Solves ``v t_r + v² / (2 a) = s`` for ``v``: ``t_r`` of reaction, then braking at ``a``.
    Zero at or past the limit (``s <= 0``).
    """
    s = np.maximum(np.asarray(distance, dtype=float), 0.0)
    reaction = acceleration * reaction_time
    return np.sqrt(reaction**2 + 2.0 * acceleration * s) - reaction


class SafetyFilter:
    """Per-tick QP that projects a requested dual-arm command onto the safe set.

    The filter remembers its last output (for the acceleration limit) and the grasp reference
    distance; :meth:`reset` clears both.

    Args:
        config: limits and the QP solver.
    """

    def __init__(self, config: SafetyFilterConfig | None = None) -> None:
        self.config = config or SafetyFilterConfig()
        self._solver = casadi.conic(
            "safety_filter",
            self.config.solver,
            {"h": casadi.Sparsity.diag(6), "a": casadi.Sparsity.dense(1, 6)},
            {"error_on_fail": False, **_QUIET.get(self.config.solver, {})},
        )
        self._weights = np.tile([1.0, 1.0, self.config.angular_weight], 2)
        self._hessian = casadi.DM(np.diag(2.0 * self._weights))
        self._previous = np.zeros(6)
        self._grasp_reference: float | None = None

    @property
    def grasp_reference(self) -> float | None:
        """Pad distance at the start of the current two-arm grasp, m (None when not grasping)."""
        return self._grasp_reference

    @property
    def previous(self) -> np.ndarray:
        """(6,) twists of the last output, the reference of the acceleration limit."""
        return self._previous.copy()

    def reset(self, previous: DualArmCommand | None = None) -> None:
        """Forget the grasp reference and restart the acceleration limit from ``previous``."""
        self._previous = np.zeros(6) if previous is None else _twists(previous)
        self._grasp_reference = None

    def filter(
        self,
        requested: DualArmCommand,
        state: DualArmState,
        grasp_span: tuple[float, float] | None = None,
    ) -> SafetyFilterResult:
        """The safe command closest to ``requested`` for the arms in ``state``.

        Args:
            requested: the policy's dual-arm command.
            state: the latest measured state of both arms.
            grasp_span: while both pads grasp, the (closest, farthest) pad distance the fabric
                between them allows, m, instead of the configured band around the distance at
                which the grasp began. A coarse policy that pulls a wrinkle out passes the
                grasped fabric's rest length here (see :func:`control.grasp_span.grasp_span`).

        Returns:
            The filtered command with diagnostics; a safe stop if the QP is infeasible.
        """
        c = self.config
        forces = np.clip([requested.left.fz, requested.right.fz], 0.0, c.max_force)
        request = _twists(requested)
        grasping = state.left.fz >= c.grasp_force and state.right.fz >= c.grasp_force
        pads = np.array([state.left.position[:2], state.right.position[:2]])
        offset = pads[1] - pads[0]
        distance = float(np.linalg.norm(offset))
        if not grasping:
            self._grasp_reference = None
        elif self._grasp_reference is None:
            self._grasp_reference = distance

        lower, upper = self._box(pads)
        if np.any(lower > upper + _TOLERANCE):
            axis = _AXES[int(np.argmax(lower - upper))]
            return self._stop(forces, grasping, f"bounds on {axis} contradict each other", 0.0)
        upper = np.maximum(upper, lower)

        span = grasp_span if grasping else None
        row, row_lower, row_upper = self._distance_row(offset, distance, span)
        started = time.perf_counter()
        try:
            solution = self._solver(
                h=self._hessian,
                g=-2.0 * self._weights * request,
                a=casadi.DM(row).T,
                lba=row_lower,
                uba=row_upper,
                lbx=lower,
                ubx=upper,
            )
            success = bool(self._solver.stats()["success"])
            status = str(self._solver.stats()["return_status"])
        except RuntimeError as error:
            success, status, solution = False, str(error), None
        elapsed = time.perf_counter() - started
        if not success:
            why = f"QP failed ({self.config.solver} status {status})"
            return self._stop(forces, grasping, why, elapsed)

        twists = np.clip(np.asarray(solution["x"]).reshape(6), lower, upper)
        rate = float(row @ twists)
        if not (row_lower - 1e-7 <= rate <= row_upper + 1e-7):
            return self._stop(
                forces, grasping, f"QP solution breaks the pad-distance bounds ({status})", elapsed
            )
        self._previous = twists
        requested_forces = np.array([requested.left.fz, requested.right.fz])
        modified = bool(
            np.max(np.abs(twists - request)) > 1e-7 or np.any(forces != requested_forces)
        )
        reason = "request modified to satisfy the limits" if modified else "request within limits"
        command = _command(twists, forces)
        return SafetyFilterResult(command, True, modified, reason, grasping, elapsed)

    def _box(self, pads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        workspace = c.workspace
        a, t_r = c.max_linear_acceleration, c.reaction_time
        lower = np.maximum(-c.speed_limits, self._previous - c.step_limits)
        upper = np.minimum(c.speed_limits, self._previous + c.step_limits)
        for arm, pad in enumerate(pads):
            linear = slice(3 * arm, 3 * arm + 2)
            upper[linear] = np.minimum(upper[linear], braking_speed(workspace.upper - pad, a, t_r))
            lower[linear] = np.maximum(lower[linear], -braking_speed(pad - workspace.lower, a, t_r))
        return lower, upper

    def _distance_row(
        self, offset: np.ndarray, distance: float, span: tuple[float, float] | None
    ) -> tuple[np.ndarray, float, float]:
        c = self.config
        a, t_r = c.max_linear_acceleration, c.reaction_time
        direction = offset / distance if distance > 0 else np.array([1.0, 0.0])
        row = np.concatenate([-direction, [0.0], direction, [0.0]])
        closest = c.min_pad_distance
        farthest = np.inf
        if span is not None:
            closest, farthest = max(closest, span[0]), span[1]
        elif self._grasp_reference is not None:
            closest = max(closest, self._grasp_reference - c.max_grasp_compression)
            farthest = self._grasp_reference + c.max_grasp_stretch
        row_lower = -float(braking_speed(distance - closest, a, t_r))
        row_upper = (
            float(braking_speed(farthest - distance, a, t_r)) if farthest < np.inf else np.inf
        )
        return row, row_lower, row_upper

    def _stop(
        self, forces: np.ndarray, grasping: bool, why: str, elapsed: float
    ) -> SafetyFilterResult:
        self._previous = np.zeros(6)
        command = _command(np.zeros(6), forces)
        return SafetyFilterResult(command, False, True, f"safe stop: {why}", grasping, elapsed)


def _twists(command: DualArmCommand) -> np.ndarray:
    return np.array(
        [
            command.left.vx,
            command.left.vy,
            command.left.wz,
            command.right.vx,
            command.right.vy,
            command.right.wz,
        ]
    )


def _command(twists: np.ndarray, forces: np.ndarray) -> DualArmCommand:
    left = ArmCommand(*twists[:3], fz=float(forces[0]))
    right = ArmCommand(*twists[3:], fz=float(forces[1]))
    return DualArmCommand(left, right)
