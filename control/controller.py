"""The control facade a behaviour-tree leaf calls once per tick.

``DualArmController.step`` chains the policy's (or the visual-servoing law's) requested command
through the safety filter and one Ruckig smoother per arm, and returns the per-arm setpoints:
the safe :class:`ArmCommand` s with their jerk-limited low-level twist profiles attached. The
arms' own impedance law (:mod:`control.impedance`) then tracks those profiles and the desired
forces.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from control.safety_filter import SafetyFilter, SafetyFilterConfig, SafetyFilterResult
from control.smoothing import ArmSmoother, SmootherConfig
from hardware.interfaces import ArmCommand, DualArmCommand, DualArmState


@dataclass(frozen=True)
class ControllerConfig:
    """Configuration of the filter-and-smooth chain.

    Attributes:
        safety: limits of the safety filter; its control period sets the tick, and its reaction
            time must cover the smoothers' lag (one control period plus ``a / j``).
        smoother: limits and rates of both arms' smoothers; its velocity limits must admit every
            command the filter lets through and its control rate must match the filter's period.
    """

    safety: SafetyFilterConfig = field(default_factory=SafetyFilterConfig)
    smoother: SmootherConfig = field(default_factory=SmootherConfig)

    def __post_init__(self) -> None:
        rate = 1.0 / self.safety.control_period
        if not np.isclose(self.smoother.control_rate_hz, rate):
            raise ValueError(
                f"smoother.control_rate_hz ({self.smoother.control_rate_hz}) must equal "
                f"1 / safety.control_period ({rate})"
            )
        safety, smoother = self.safety, self.smoother
        if safety.max_linear_speed > smoother.max_linear_speed:
            raise ValueError(
                f"safety.max_linear_speed ({safety.max_linear_speed}) must not exceed "
                f"smoother.max_linear_speed ({smoother.max_linear_speed})"
            )
        lag = safety.control_period + smoother.max_linear_acceleration / smoother.max_linear_jerk
        if safety.reaction_time < lag:
            raise ValueError(
                f"safety.reaction_time ({safety.reaction_time}) must cover the smoother lag "
                f"control_period + max_linear_acceleration / max_linear_jerk ({lag})"
            )
        if safety.max_angular_speed > smoother.max_angular_speed:
            raise ValueError(
                f"safety.max_angular_speed ({safety.max_angular_speed}) must not exceed "
                f"smoother.max_angular_speed ({smoother.max_angular_speed})"
            )

    def at_rate(self, control_rate_hz: float) -> ControllerConfig:
        """This config with the safety filter and the smoothers at ``control_rate_hz``."""
        return replace(
            self,
            safety=replace(self.safety, control_period=1.0 / control_rate_hz),
            smoother=replace(self.smoother, control_rate_hz=control_rate_hz),
        )


@dataclass(frozen=True)
class ControllerStep:
    """What one tick of the controller produced.

    Attributes:
        command: the safe dual-arm command, each arm's ``profile`` holding its (K, 3)
            jerk-limited twists for the coming control period.
        safety: the safety filter's result (feasibility, reason, solve time).
    """

    command: DualArmCommand
    safety: SafetyFilterResult


class DualArmController:
    """Requested command → safety filter → per-arm Ruckig smoothing → per-arm setpoints.

    Args:
        config: filter and smoother configuration.
    """

    def __init__(self, config: ControllerConfig | None = None) -> None:
        self.config = config or ControllerConfig()
        self.safety_filter = SafetyFilter(self.config.safety)
        self.smoothers = (ArmSmoother(self.config.smoother), ArmSmoother(self.config.smoother))

    def reset(self) -> None:
        """Assume both arms at rest: clear the filter's memory and the smoothers' state."""
        self.safety_filter.reset()
        for smoother in self.smoothers:
            smoother.reset()

    def step(
        self,
        requested: DualArmCommand,
        state: DualArmState,
        grasp_span: tuple[float, float] | None = None,
    ) -> ControllerStep:
        """Filter and smooth one requested dual-arm command.

        Args:
            requested: the command the policy asks for.
            state: the latest measured state of both arms.
            grasp_span: optional pad-distance bounds while both grasp, see
                :meth:`control.safety_filter.SafetyFilter.filter`.

        Returns:
            The safe command with its low-level profiles and the filter's diagnostics.

        Raises:
            control.smoothing.SmoothingError: if Ruckig fails on a filtered command.
        """
        result = self.safety_filter.filter(requested, state, grasp_span)
        safe = result.command
        left, right = (
            _with_profile(arm, smoother)
            for arm, smoother in zip((safe.left, safe.right), self.smoothers, strict=True)
        )
        return ControllerStep(DualArmCommand(left, right), result)


def _with_profile(command: ArmCommand, smoother: ArmSmoother) -> ArmCommand:
    return replace(command, profile=smoother.smooth([command.vx, command.vy, command.wz]))
