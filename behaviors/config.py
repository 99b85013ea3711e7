"""Typed configuration of the RTFF tree: guard thresholds with hysteresis, safety limits, rates.

Every guard switches with two thresholds (:class:`Hysteresis`): it becomes true when its value
crosses the *enter* threshold and stays true until the value crosses the *leave* threshold, so a
value hovering at one threshold does not make the phases chatter. Units are SI (m, rad, N, s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from control.grasp_points import GraspPointConfig, PadTransferConfig


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def _finite(name: str, value: float) -> None:
    _require(math.isfinite(value), f"{name} must be finite, got {value}")


def _positive(name: str, value: float) -> None:
    _require(math.isfinite(value) and value > 0, f"{name} must be finite and > 0, got {value}")


@dataclass(frozen=True)
class Hysteresis:
    """A two-threshold switch on a scalar.

    With ``above=True`` the switch turns on when ``value >= enter`` and stays on while
    ``value >= leave`` (so ``leave <= enter``); with ``above=False`` it turns on when
    ``value <= enter`` and stays on while ``value <= leave`` (so ``leave >= enter``). A non-finite
    value always turns it off.

    Attributes:
        enter: threshold to switch on.
        leave: threshold the value must cross to switch off again.
        above: whether "on" means large values (True) or small values (False).
    """

    enter: float
    leave: float
    above: bool

    def __post_init__(self) -> None:
        _finite("enter", self.enter)
        _finite("leave", self.leave)
        if self.above:
            _require(self.leave <= self.enter, f"leave must be <= enter, got {self}")
        else:
            _require(self.leave >= self.enter, f"leave must be >= enter, got {self}")

    def update(self, active: bool, value: float) -> bool:
        """The switch's next state, given its current state and the new value."""
        if not math.isfinite(value):
            return False
        threshold = self.leave if active else self.enter
        return value >= threshold if self.above else value <= threshold

    def threshold(self, active: bool) -> float:
        """The threshold that applies in state ``active``."""
        return self.leave if active else self.enter


@dataclass(frozen=True)
class ConvergenceConfig:
    """When the servoing has converged (``HasConverged``).

    The rule counts *fresh estimates*, not ticks: the tree ticks at the control rate while the
    estimator runs slower, and a tick that sees no new estimate adds no evidence. Converged when
    ‖ē‖ and |θ| are within their enter tolerances for ``hold_estimates`` consecutive fresh
    estimates, or when they are within the stall tolerances and ‖ē‖ has decreased by less than
    ``min_progress_m`` over the last ``stall_estimates`` fresh estimates taken while servoing
    (no further progress).
    It stays converged until ‖ē‖ or |θ| crosses its leave tolerance. Nothing is carried over a
    gap: a tick on which ``HasConverged`` is not evaluated starts the count again.

    Attributes:
        error_m: enter/leave tolerance on ‖ē‖, m (default 5 mm / 8 mm).
        angle_rad: enter/leave tolerance on |θ|, rad (default 0.5° / 0.8°).
        hold_estimates: consecutive fresh estimates within tolerance to declare convergence, K.
        stall_error_m: ‖ē‖ below which a stall counts as converged, m; at most the leave
            tolerance of ``error_m``.
        stall_angle_rad: |θ| below which a stall counts as converged, rad; at most the leave
            tolerance of ``angle_rad``.
        stall_estimates: length of the no-progress window, fresh estimates.
        min_progress_m: decrease of ‖ē‖ over the window that still counts as progress, m.
    """

    error_m: Hysteresis = field(default_factory=lambda: Hysteresis(0.005, 0.008, above=False))
    angle_rad: Hysteresis = field(
        default_factory=lambda: Hysteresis(math.radians(0.5), math.radians(0.8), above=False)
    )
    hold_estimates: int = 5
    stall_error_m: float = 0.008
    stall_angle_rad: float = math.radians(0.8)
    stall_estimates: int = 50
    min_progress_m: float = 0.0005

    def __post_init__(self) -> None:
        for name in ("error_m", "angle_rad"):
            _require(not getattr(self, name).above, f"{name} must switch on small values")
        _require(
            self.hold_estimates >= 1, f"hold_estimates must be >= 1, got {self.hold_estimates}"
        )
        _require(
            self.stall_estimates >= 2, f"stall_estimates must be >= 2, got {self.stall_estimates}"
        )
        _positive("stall_error_m", self.stall_error_m)
        _positive("stall_angle_rad", self.stall_angle_rad)
        _positive("min_progress_m", self.min_progress_m)
        _require(
            self.stall_error_m <= self.error_m.leave,
            f"stall_error_m must be <= the leave tolerance {self.error_m.leave}, "
            f"got {self.stall_error_m}",
        )
        _require(
            self.stall_angle_rad <= self.angle_rad.leave,
            f"stall_angle_rad must be <= the leave tolerance {self.angle_rad.leave}, "
            f"got {self.stall_angle_rad}",
        )


@dataclass(frozen=True)
class GuardThresholds:
    """Thresholds of the phase guards (eq. 2 of the method), each with hysteresis.

    Attributes:
        flatness: Φ for ``IsFabricFlat`` (default on at ε_Φ = 0.95, off below 0.93).
        alignment_m: ‖ē‖ for ``IsRoughlyAligned`` (default on at ε_ē = 0.05 m, off above 0.06).
        grasp_force_n: the smaller of both pads' F_z for ``AreBothArmsGrasping`` (default on at
            F_z^g = 2.5 N, off below 2.0 N).
        estimate_age_s: estimate age for ``IsEstimateFresh`` (default on at 0.25 s, off above
            0.5 s).
        flatness_leave_estimates: consecutive fresh estimates below the flatness leave
            threshold that switch ``IsFabricFlat`` off (1: the first, as in the method).
        convergence: tolerances of ``HasConverged``.
    """

    flatness: Hysteresis = field(default_factory=lambda: Hysteresis(0.95, 0.93, above=True))
    alignment_m: Hysteresis = field(default_factory=lambda: Hysteresis(0.05, 0.06, above=False))
    grasp_force_n: Hysteresis = field(default_factory=lambda: Hysteresis(2.5, 2.0, above=True))
    estimate_age_s: Hysteresis = field(default_factory=lambda: Hysteresis(0.25, 0.5, above=False))
    flatness_leave_estimates: int = 1
    convergence: ConvergenceConfig = field(default_factory=ConvergenceConfig)

    def __post_init__(self) -> None:
        _require(self.flatness.above, "flatness must switch on large values")
        _require(
            self.flatness_leave_estimates >= 1,
            f"flatness_leave_estimates must be >= 1, got {self.flatness_leave_estimates}",
        )
        _require(
            self.flatness.leave >= 0.0 and self.flatness.enter <= 1.0,
            f"flatness thresholds must lie in [0, 1], got {self.flatness}",
        )
        _require(not self.alignment_m.above, "alignment_m must switch on small values")
        _require(self.alignment_m.enter > 0, f"alignment_m must be > 0, got {self.alignment_m}")
        _require(self.grasp_force_n.above, "grasp_force_n must switch on large values")
        _require(
            self.grasp_force_n.leave > 0, f"grasp_force_n must be > 0, got {self.grasp_force_n}"
        )
        _require(not self.estimate_age_s.above, "estimate_age_s must switch on small values")
        _require(
            self.estimate_age_s.enter > 0, f"estimate_age_s must be > 0, got {self.estimate_age_s}"
        )


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of the ``Safety`` branch; any violation latches a safety stop.

    Attributes:
        max_force_n: largest contact force magnitude on either pad, N.
        max_arm_age_s: largest age of the arm states (now minus their timestamps), s.
        max_estimate_age_s: largest age of the fabric estimate (lost perception) once the first
            estimate has arrived, s.
        estimate_grace_s: largest time from the first tick to the first estimate (a real camera
            and estimator warming up), s; in simulation the first estimate arrives on the first
            tick.
        max_frame_age_s: largest age of the camera frame, s.
        max_frozen_frame_s: longest frame time over which the camera may deliver new frames
            with an unchanged image (a hung driver repeating its buffer), s; like
            ``max_frame_age_s``, 20 ticks and 10 estimates. Sensor noise makes every real frame
            differ, and so does the simulated camera's; a noiseless camera watching a still
            scene trips it too.
        lifted_force_n: F_z below which a pad counts as lifted off the fabric, N.
        lift_timeout_s: how long the stop waits for both pads to lift before it gives up, s.
    """

    max_force_n: float = 20.0
    max_arm_age_s: float = 0.25
    max_estimate_age_s: float = 1.0
    estimate_grace_s: float = 5.0
    max_frame_age_s: float = 1.0
    max_frozen_frame_s: float = 1.0
    lifted_force_n: float = 0.5
    lift_timeout_s: float = 2.0

    def __post_init__(self) -> None:
        for name in (
            "max_force_n",
            "max_arm_age_s",
            "max_estimate_age_s",
            "estimate_grace_s",
            "max_frame_age_s",
            "max_frozen_frame_s",
            "lifted_force_n",
            "lift_timeout_s",
        ):
            _positive(name, getattr(self, name))


@dataclass(frozen=True)
class HandoffConfig:
    """When ``GraspForHandoff`` gives up a grasp, and when it gives up the handoff.

    A grasp attempt fails when the pads make no progress towards holding the panel for
    ``no_progress_s`` (no pad comes closer to its grasp point by the transfer's position
    tolerance, and no stage of the transfer is reached: lifted, moved, pressing), or after
    ``attempt_timeout_s`` in any case (pads that slip off their points and press again). The next
    attempt grasps points ``distinct_m`` away from every point tried before; after
    ``max_attempts`` failed attempts the handoff gives up and leaves the panel to the coarse
    phase for ``pause_s`` before it tries again. It gives up too once it has run ``max_total_s``
    in all without handing over to servoing, over any number of entries (a noisy estimate that
    drops the handoff's guards again and again restarts the attempts each time).

    Attributes:
        no_progress_s: longest time without progress in one attempt, s.
        attempt_timeout_s: longest time of one attempt, s.
        max_attempts: attempts, each on distinct grasp points, before the handoff gives up.
        distinct_m: smallest distance of a new attempt's grasp points from earlier ones, m.
        pause_s: how long the handoff leaves the panel to the coarse phase after giving up, s.
        max_total_s: handoff time, summed over its entries since it last handed over to
            servoing (or since the target was set), after which it gives up, s.
    """

    no_progress_s: float = 3.0
    attempt_timeout_s: float = 20.0
    max_attempts: int = 3
    distinct_m: float = 0.05
    pause_s: float = 10.0
    max_total_s: float = 30.0

    def __post_init__(self) -> None:
        for name in ("no_progress_s", "attempt_timeout_s", "pause_s", "max_total_s"):
            _positive(name, getattr(self, name))
        _require(self.distinct_m >= 0, f"distinct_m must be >= 0, got {self.distinct_m}")
        _require(self.max_attempts >= 1, f"max_attempts must be >= 1, got {self.max_attempts}")
        _require(
            self.no_progress_s <= self.attempt_timeout_s,
            f"no_progress_s ({self.no_progress_s}) must not exceed attempt_timeout_s "
            f"({self.attempt_timeout_s})",
        )


@dataclass(frozen=True)
class HomeConfig:
    """Where ``ReleaseAndGoHome`` parks the pads.

    Attributes:
        left_xy: home of the left pad in Σw, m.
        right_xy: home of the right pad in Σw, m.
    """

    left_xy: tuple[float, float] = (-0.35, 0.0)
    right_xy: tuple[float, float] = (0.35, 0.0)

    def __post_init__(self) -> None:
        for name in ("left_xy", "right_xy"):
            value = getattr(self, name)
            _require(
                len(value) == 2 and all(math.isfinite(v) for v in value),
                f"{name} must be two finite numbers, got {value}",
            )


@dataclass(frozen=True)
class PlacementConfig:
    """The check of the released panel once the pads are home (``ConfirmPlacement``).

    The check passes on the first estimate captured with the pads home when it is within the
    leave tolerances of convergence and of the flatness guard; a failed check makes the tree take
    the panel up again (a *re-take*). After ``max_retakes`` re-takes of one target, the next
    check ends the episode whatever it finds (and says so), so an estimate that is biased the
    same way on every grasp cannot keep the panel in a loop until the timeout.

    Attributes:
        check: False ends the episode on reaching home, as the method does. Ignored without
            visual servoing.
        max_retakes: re-takes of one target at most, >= 0.
    """

    check: bool = True
    max_retakes: int = 1

    def __post_init__(self) -> None:
        _require(self.max_retakes >= 0, f"max_retakes must be >= 0, got {self.max_retakes}")


@dataclass(frozen=True)
class TreeConfig:
    """Everything ``create_root`` needs to build the tree.

    Attributes:
        thresholds: the guards' thresholds.
        safety: the safety limits.
        grasp_points: how ``GraspForHandoff`` chooses its two grasp points.
        handoff: when ``GraspForHandoff`` gives up a grasp and the handoff.
        transfer: how pads lift, move and press (handoff and going home).
        home: where the pads go when the episode is done.
        visual_servo: False builds the ablation "w/o VS": the coarse policy runs for
            ``coarse_only_duration_s`` and then the pads release and go home.
        servo_max_occlusion: while the estimate reports the pads hiding more than this
            fraction of the panel, servoing holds the pads still instead of acting on it;
            None (default): never. The method's guideline is 0.4 (the estimate degrades
            steeply past 40 % occlusion); the README's "Behaviour tree semantics" has the
            measured comparison that left it off by default.
        coarse_only_duration_s: duration of the coarse policy in the w/o VS variant, s.
        placement: whether and how often ``Done`` checks the panel with the pads home.
    """

    thresholds: GuardThresholds = field(default_factory=GuardThresholds)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    grasp_points: GraspPointConfig = field(default_factory=GraspPointConfig)
    handoff: HandoffConfig = field(default_factory=HandoffConfig)
    transfer: PadTransferConfig = field(default_factory=PadTransferConfig)
    home: HomeConfig = field(default_factory=HomeConfig)
    visual_servo: bool = True
    servo_max_occlusion: float | None = None
    coarse_only_duration_s: float = 90.0
    placement: PlacementConfig = field(default_factory=PlacementConfig)

    def __post_init__(self) -> None:
        _positive("coarse_only_duration_s", self.coarse_only_duration_s)
        occlusion = self.servo_max_occlusion
        _require(
            occlusion is None or 0.0 <= occlusion < 1.0,
            f"servo_max_occlusion must be in [0, 1) or null, got {occlusion}",
        )
        _require(
            self.transfer.press_force_n >= self.thresholds.grasp_force_n.enter,
            f"transfer.press_force_n ({self.transfer.press_force_n}) must reach the grasp force "
            f"F_z^g ({self.thresholds.grasp_force_n.enter})",
        )
