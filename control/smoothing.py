"""Jerk-limited smoothing of the 20 Hz twist commands with Ruckig's velocity interface.

Each control tick hands an :class:`ArmSmoother` a target twist ``(v_x, v_y, ω_z)``; it runs
Ruckig at the low-level rate for one control period and returns the sampled twists. The
trajectory is continuous across ticks: the next tick starts from the velocity and acceleration
the last sample reached, so a new target (a stop included) is approached within the
acceleration and jerk limits. The axes are not time-synchronised: each reaches its target as
fast as its own limits allow, so a braking axis is never slowed down to match another.

Ruckig's velocity interface does not enforce velocity limits, so targets beyond them are
refused; starting at rest and given targets within the limits, the time-optimal profiles never
overshoot them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
)

DOFS = 3  # v_x, v_y, ω_z


class SmoothingError(RuntimeError):
    """Ruckig rejected an input or failed to compute a trajectory."""


@dataclass(frozen=True)
class SmootherConfig:
    """Limits and rates of one arm's smoother.

    Attributes:
        max_linear_speed: velocity limit of v_x and v_y, m/s.
        max_linear_acceleration: acceleration limit of v_x and v_y, m/s².
        max_linear_jerk: jerk limit of v_x and v_y, m/s³.
        max_angular_speed: yaw-rate limit, rad/s.
        max_angular_acceleration: yaw acceleration limit, rad/s².
        max_angular_jerk: yaw jerk limit, rad/s³.
        low_level_rate_hz: rate of the sampled profile, Hz.
        control_rate_hz: rate of the commands being smoothed, Hz; must divide the low-level rate.
    """

    max_linear_speed: float = 0.1
    max_linear_acceleration: float = 0.5
    max_linear_jerk: float = 10.0
    max_angular_speed: float = 0.5
    max_angular_acceleration: float = 2.5
    max_angular_jerk: float = 50.0
    low_level_rate_hz: float = 500.0
    control_rate_hz: float = field(default=20.0, metadata={"derived_from": "control_rate_hz"})

    def __post_init__(self) -> None:
        for name in (
            "max_linear_speed",
            "max_linear_acceleration",
            "max_linear_jerk",
            "max_angular_speed",
            "max_angular_acceleration",
            "max_angular_jerk",
            "low_level_rate_hz",
            "control_rate_hz",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        ratio = self.low_level_rate_hz / self.control_rate_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                "low_level_rate_hz must be an integer multiple of control_rate_hz, got "
                f"{self.low_level_rate_hz} / {self.control_rate_hz}"
            )

    @property
    def samples_per_tick(self) -> int:
        """Low-level samples per control period (25 at the defaults)."""
        return round(self.low_level_rate_hz / self.control_rate_hz)

    @property
    def velocity_limits(self) -> np.ndarray:
        """(3,) velocity limits of ``(v_x, v_y, ω_z)``."""
        return np.array([self.max_linear_speed, self.max_linear_speed, self.max_angular_speed])

    @property
    def acceleration_limits(self) -> np.ndarray:
        """(3,) acceleration limits of ``(v_x, v_y, ω_z)``."""
        a, w = self.max_linear_acceleration, self.max_angular_acceleration
        return np.array([a, a, w])

    @property
    def jerk_limits(self) -> np.ndarray:
        """(3,) jerk limits of ``(v_x, v_y, ω_z)``."""
        return np.array([self.max_linear_jerk, self.max_linear_jerk, self.max_angular_jerk])


class ArmSmoother:
    """Ruckig velocity-interface smoother for one arm's planar twist, built once.

    Args:
        config: limits and rates.

    Raises:
        SmoothingError: if Ruckig rejects the configured limits.
    """

    def __init__(self, config: SmootherConfig | None = None) -> None:
        self.config = config or SmootherConfig()
        self._ruckig = Ruckig(DOFS, 1.0 / self.config.low_level_rate_hz)
        self._input = InputParameter(DOFS)
        self._output = OutputParameter(DOFS)
        self._input.control_interface = ControlInterface.Velocity
        self._input.synchronization = Synchronization.No
        self._input.max_velocity = self.config.velocity_limits.tolist()
        self._input.max_acceleration = self.config.acceleration_limits.tolist()
        self._input.max_jerk = self.config.jerk_limits.tolist()
        self.reset()
        self._validate()

    def reset(self, velocity: np.ndarray | None = None) -> None:
        """Restart from ``velocity`` (default rest) with zero acceleration.

        Raises:
            ValueError: if the velocity is not finite or exceeds the velocity limits.
        """
        start = np.zeros(DOFS) if velocity is None else _twist(velocity, "velocity")
        self._check_within_limits(start, "start velocity")
        self._input.current_position = [0.0] * DOFS
        self._input.current_velocity = start.tolist()
        self._input.current_acceleration = [0.0] * DOFS
        self._input.target_velocity = start.tolist()
        self._input.target_acceleration = [0.0] * DOFS

    @property
    def velocity(self) -> np.ndarray:
        """(3,) twist the last sample reached."""
        return np.array(self._input.current_velocity)

    @property
    def acceleration(self) -> np.ndarray:
        """(3,) acceleration the last sample reached."""
        return np.array(self._input.current_acceleration)

    def smooth(self, target: np.ndarray) -> np.ndarray:
        """Advance one control period towards the target twist.

        Args:
            target: (3,) target twist ``(v_x, v_y, ω_z)`` within the velocity limits.

        Returns:
            (K, 3) twists at the low-level rate, the first one low-level step after the tick
            and the last one at the next tick; ``K = samples_per_tick``.

        Raises:
            ValueError: if the target is not finite or exceeds the velocity limits.
            SmoothingError: if Ruckig rejects the input or fails.
        """
        target = _twist(target, "target twist")
        self._check_within_limits(target, "target twist")
        self._input.current_position = [0.0] * DOFS
        self._input.target_velocity = target.tolist()
        samples = np.empty((self.config.samples_per_tick, DOFS))
        for k in range(len(samples)):
            try:
                result = self._ruckig.update(self._input, self._output)
            except RuckigError as error:
                raise SmoothingError(f"Ruckig failed for target {target}: {error}") from error
            if result not in (Result.Working, Result.Finished):
                raise SmoothingError(f"Ruckig failed with {result} for target {target}")
            samples[k] = self._output.new_velocity
            self._output.pass_to_input(self._input)
        return samples

    def _check_within_limits(self, twist: np.ndarray, name: str) -> None:
        limits = self.config.velocity_limits
        if np.any(np.abs(twist) > limits * (1.0 + 1e-9)):
            raise ValueError(f"{name} {twist} exceeds the velocity limits {limits}")

    def _validate(self) -> None:
        try:
            valid = self._ruckig.validate_input(self._input, True, True)
        except RuckigError as error:
            raise SmoothingError(f"Ruckig rejects the smoother limits: {error}") from error
        if not valid:
            raise SmoothingError("Ruckig rejects the smoother limits")


def _twist(values: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.shape != (DOFS,) or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be 3 finite values (v_x, v_y, ω_z), got {values}")
    return array
