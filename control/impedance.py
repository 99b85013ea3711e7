"""Cartesian impedance with force tracking in z: the law a pad runs at its low-level rate.

The pad's generalised coordinates are ``q = (x, y, z, yaw)``. Planar motion and yaw are
compliant: the pad behaves like a mass-spring-damper pulled towards the smoothed setpoint,

    F_xy = K_xy (p_d - p) + D_xy (v_d - v),      τ_z = K_ψ wrap(ψ_d - ψ) + D_ψ (ω_d - ω),

with critical damping by default, ``D = 2 ζ sqrt(K m)`` for the virtual mass (or yaw inertia)
``m`` and ``ζ = 1``. The vertical axis has two modes chosen by the desired force ``F_z^d``:

* pressing (``F_z^d > 0``): explicit force control with feed-forward and proportional force
  feedback plus damping, ``F_z = -(F_z^d + k_f (F_z^d - F_z)) - D_c (ż - ż_r)``. The applied
  force is negative (down) while the measured contact force ``F_z`` is positive; at rest the
  contact balances the applied force, so ``F_z = F_z^d`` exactly, without an integrator. Against a
  contact of stiffness ``k_c`` the closed loop is a mass-spring-damper of stiffness
  ``(1 + k_f) k_c``; the damping ``D_c`` is sized to make it critically damped for the configured
  contact stiffness estimate (stiffer contacts are under-, softer ones over-damped). The damping
  reference ``ż_r`` is ``-approach_speed`` while the pad feels no contact and 0 once it does, so
  a pad in the air descends at least at the approach speed instead of creeping down at
  ``(1 + k_f) F_z^d / D_c``;
* hovering (``F_z^d == 0``): the pad tracks the hover height with the z impedance.

The returned wrench excludes gravity (an arm compensates its own weight) and is saturated to the
configured force and torque limits, so a pad can never be pushed down harder than
``force_limit``.

The arithmetic is the compiled kernel :func:`hardware.pad_law.pad_wrench`, which an arm runs at
its low-level rate: :class:`ImpedanceController` turns the configuration into its gains and is a
:class:`~hardware.interfaces.PadLawController`, so the simulator runs the same law inside its
compiled loop instead of calling :meth:`ImpedanceController.wrench` every tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hardware.pad_law import (
    G_APPROACH_SPEED,
    G_CONTACT_DAMPING,
    G_DAMPING_XY,
    G_DAMPING_YAW,
    G_DAMPING_Z,
    G_FORCE_GAIN,
    G_FORCE_LIMIT,
    G_HOVER_HEIGHT,
    G_PLANAR_FORCE_LIMIT,
    G_STIFFNESS_XY,
    G_STIFFNESS_YAW,
    G_STIFFNESS_Z,
    G_TORQUE_LIMIT,
    GAINS,
    check_gains,
    pad_wrench,
)


def critical_damping(stiffness: float, mass: float, ratio: float = 1.0) -> float:
    """Damping ``d = 2 ζ sqrt(k m)`` of a mass-spring-damper with damping ratio ``ζ``.

    Args:
        stiffness: spring stiffness ``k`` (N/m or N m/rad).
        mass: mass ``m`` (kg) or inertia (kg m²).
        ratio: damping ratio ``ζ``; 1 is critical damping.

    Returns:
        The damping coefficient (N s/m or N m s/rad).
    """
    if stiffness < 0 or mass <= 0 or ratio < 0:
        raise ValueError(
            f"critical damping needs stiffness >= 0, mass > 0 and ratio >= 0, "
            f"got {stiffness}, {mass}, {ratio}"
        )
    return float(2.0 * ratio * np.sqrt(stiffness * mass))


@dataclass(frozen=True)
class ImpedanceConfig:
    """Gains and limits of the pad impedance law (SI units).

    A damping left at ``None`` is set in ``__post_init__`` from the damping ratio, so after
    construction every damping field holds a number.

    Attributes:
        mass: virtual mass of the pad along x, y and z, kg.
        yaw_inertia: virtual inertia of the pad about z, kg m².
        stiffness_xy: planar stiffness ``K_xy``, N/m.
        stiffness_yaw: yaw stiffness ``K_ψ``, N m/rad.
        stiffness_z: vertical stiffness used to hold the hover height, N/m.
        damping_ratio: ``ζ`` of every axis whose damping is not given explicitly.
        damping_xy: planar damping ``D_xy``, N s/m (default ``2 ζ sqrt(K_xy m)``).
        damping_yaw: yaw damping ``D_ψ``, N m s/rad (default ``2 ζ sqrt(K_ψ I)``).
        damping_z: vertical damping while hovering, N s/m (default ``2 ζ sqrt(K_z m)``).
        force_gain: dimensionless proportional gain ``k_f`` on the force error while pressing.
        contact_stiffness: expected stiffness of the pad–fabric–table contact, N/m; only used to
            size the pressing damping.
        contact_damping: vertical damping while pressing ``D_c``, N s/m
            (default ``2 ζ sqrt((1 + k_f) k_c m)``).
        force_limit: largest downward force the law applies, N; desired forces above it are
            clipped to it.
        planar_force_limit: largest planar force magnitude, N.
        torque_limit: largest yaw torque magnitude, N m.
        hover_height: pad height above the table (z = 0) while not pressing, m.
        approach_speed: extra descent speed of a pressing pad that feels no contact yet, m/s.
    """

    mass: float = 1.0
    yaw_inertia: float = 0.01
    stiffness_xy: float = 400.0
    stiffness_yaw: float = 4.0
    stiffness_z: float = 400.0
    damping_ratio: float = 1.0
    damping_xy: float | None = None
    damping_yaw: float | None = None
    damping_z: float | None = None
    force_gain: float = 1.0
    contact_stiffness: float = 5000.0
    contact_damping: float | None = None
    force_limit: float = 15.0
    planar_force_limit: float = 40.0
    torque_limit: float = 2.0
    hover_height: float = 0.05
    approach_speed: float = 0.02

    def __post_init__(self) -> None:
        for name in (
            "mass",
            "yaw_inertia",
            "contact_stiffness",
            "force_limit",
            "planar_force_limit",
            "torque_limit",
            "hover_height",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "stiffness_xy",
            "stiffness_yaw",
            "stiffness_z",
            "damping_ratio",
            "force_gain",
            "approach_speed",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        defaults = {
            "damping_xy": (self.stiffness_xy, self.mass),
            "damping_yaw": (self.stiffness_yaw, self.yaw_inertia),
            "damping_z": (self.stiffness_z, self.mass),
            "contact_damping": ((1.0 + self.force_gain) * self.contact_stiffness, self.mass),
        }
        for name, (stiffness, mass) in defaults.items():
            value = getattr(self, name)
            if value is None:
                value = critical_damping(stiffness, mass, self.damping_ratio)
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
            object.__setattr__(self, name, float(value))
        if self.contact_damping <= 0:
            raise ValueError(
                "contact_damping must be > 0 (a pressing pad needs damping), "
                f"got {self.contact_damping}"
            )


class ImpedanceController:
    """Cartesian impedance + z force tracking for one pad; implements ``PadController``.

    The law is stateless, so one instance may serve several pads.

    Args:
        config: gains and limits; the defaults suit a 1 kg virtual pad at 500 Hz.
    """

    def __init__(self, config: ImpedanceConfig | None = None) -> None:
        self.config = c = config or ImpedanceConfig()
        gains = np.zeros(GAINS)
        gains[G_STIFFNESS_XY], gains[G_DAMPING_XY] = c.stiffness_xy, c.damping_xy
        gains[G_PLANAR_FORCE_LIMIT] = c.planar_force_limit
        gains[G_STIFFNESS_YAW], gains[G_DAMPING_YAW] = c.stiffness_yaw, c.damping_yaw
        gains[G_TORQUE_LIMIT], gains[G_FORCE_LIMIT] = c.torque_limit, c.force_limit
        gains[G_FORCE_GAIN], gains[G_APPROACH_SPEED] = c.force_gain, c.approach_speed
        gains[G_CONTACT_DAMPING] = c.contact_damping
        gains[G_STIFFNESS_Z], gains[G_DAMPING_Z] = c.stiffness_z, c.damping_z
        gains[G_HOVER_HEIGHT] = c.hover_height
        self._gains = check_gains(gains)

    def wrench(
        self,
        pose: np.ndarray,
        twist: np.ndarray,
        setpoint_pose: np.ndarray,
        setpoint_twist: np.ndarray,
        measured_fz: float,
        desired_fz: float,
    ) -> np.ndarray:
        """Generalised force ``(F_x, F_y, F_z, τ_z)`` to apply to the pad, within the limits.

        Args:
            pose: (4,) current pad pose ``(x, y, z, yaw)``.
            twist: (4,) current pad twist ``(ẋ, ẏ, ż, ω_z)``.
            setpoint_pose: (4,) smoothed pose setpoint; its z is ignored (the z axis either
                tracks the force or the configured hover height).
            setpoint_twist: (4,) smoothed twist setpoint; its ż is ignored.
            measured_fz: vertical contact force at the wrist, N (positive while pressing).
            desired_fz: desired pressing force ``F_z^d`` >= 0, N; 0 hovers.

        Returns:
            (4,) wrench in Σw; ``F_z < 0`` pushes the pad down.

        Raises:
            ValueError: on a negative desired force or inputs of the wrong shape.
        """
        if desired_fz < 0:
            raise ValueError(f"desired_fz must be >= 0 N, got {desired_fz}")
        out = np.empty(4)
        pad_wrench(
            self._gains,
            _q(pose, "pose"),
            _q(twist, "twist"),
            _q(setpoint_pose, "setpoint_pose"),
            _q(setpoint_twist, "setpoint_twist"),
            float(measured_fz),
            float(desired_fz),
            out,
        )
        return out

    def pad_law_gains(self) -> np.ndarray:
        """The gains of :func:`hardware.pad_law.pad_wrench` that :meth:`wrench` applies (a copy)."""
        return self._gains.copy()


def _q(values: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    if array.shape != (4,):
        raise ValueError(
            f"{name} must be (x, y, z, yaw)-shaped with 4 elements, got {np.shape(values)}"
        )
    return array
