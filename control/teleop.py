"""Teleoperation: an operator's device readings as the arms' commands, within limits.

:class:`TeleopMapping` turns a :class:`~hardware.teleop.device.TeleopReading` into the joint
action ``a_t = [a_L, a_R]`` each tick:

* analog axes (a SpaceMouse) pass a dead zone, the rest rescaled to [0, 1], and an expo curve
  ``(1 - e) s + e s³`` that gives fine control near the centre; discrete ones (keys) are used
  as they are;
* a pad whose deadman is not held gets zero twist; its press is held at the last force it was
  given (``release: hold``) or lifted (``release: lift``);
* the twist is scaled to ``max_linear_speed`` and ``max_angular_speed`` and turned from the
  operator's frame into Σw by ``frame_yaw_deg``; the press level is scaled to
  ``max_force_n`` (0 lifts the pad);
* a faulty reading (a lost device) enables no pad.

The mapping's limits are the operator's; the safety filter of the controller
(:class:`~control.controller.DualArmController`, the same the tree uses, with the run's config)
stands between the mapped command and the arms. :class:`OperatorPolicy` is how the command
reaches the tree: a coarse policy whose action is the operator's latest command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from control.policies.base import CoarseObservation
from control.safety_filter import SafetyFilterConfig
from hardware.interfaces import ARM_SIDES, ArmCommand, DualArmCommand
from hardware.teleop.device import PadInput, TeleopReading

RELEASES = ("hold", "lift")


@dataclass(frozen=True)
class TeleopMappingConfig:
    """How device readings become commands.

    The defaults are the method's limits elsewhere: the safety filter's speed limits
    (0.1 m/s, 0.5 rad/s) at full deflection, and a press range whose default keyboard level
    (0.4) gives the scripted expert's press force of 4 N.

    Attributes:
        max_linear_speed: pad speed at full deflection, per axis, m/s.
        max_angular_speed: yaw rate at full deflection, rad/s.
        max_force_n: desired press force at full press, N.
        dead_zone: fraction of an analog axis's range that counts as zero, in [0, 1).
        expo: weight of the cubic term of the expo curve for analog axes, in [0, 1].
        release: what a pad's press does while its deadman is not held: ``hold`` keeps the last
            force, ``lift`` lifts the pad.
        frame_yaw_deg: rotation of the operator's frame about z relative to Σw, degrees (90: the
            operator's forward is Σw's -x).
    """

    max_linear_speed: float = 0.1
    max_angular_speed: float = 0.5
    max_force_n: float = 10.0
    dead_zone: float = 0.1
    expo: float = 0.5
    release: str = "hold"
    frame_yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("max_linear_speed", "max_angular_speed", "max_force_n"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not (math.isfinite(self.dead_zone) and 0 <= self.dead_zone < 1):
            raise ValueError(f"dead_zone must lie in [0, 1), got {self.dead_zone}")
        if not (math.isfinite(self.expo) and 0 <= self.expo <= 1):
            raise ValueError(f"expo must lie in [0, 1], got {self.expo}")
        if self.release not in RELEASES:
            raise ValueError(f"release must be one of {RELEASES}, got {self.release!r}")
        if not math.isfinite(self.frame_yaw_deg):
            raise ValueError(f"frame_yaw_deg must be finite, got {self.frame_yaw_deg}")

    def check_within(self, safety: SafetyFilterConfig) -> None:
        """Refuse limits above the safety filter's (the filter would clip them anyway).

        Raises:
            ValueError: names the key and the filter's limit.
        """
        for name, limit in (
            ("max_linear_speed", safety.max_linear_speed),
            ("max_angular_speed", safety.max_angular_speed),
            ("max_force_n", safety.max_force),
        ):
            if getattr(self, name) > limit + 1e-12:
                raise ValueError(
                    f"{name} ({getattr(self, name)}) must not exceed the safety filter's "
                    f"limit ({limit})"
                )


def shape_axis(value: float, dead_zone: float, expo: float) -> float:
    """An analog axis through the dead zone and the expo curve; the result lies in [-1, 1]."""
    magnitude = min(abs(float(value)), 1.0)
    if magnitude <= dead_zone:
        return 0.0
    scaled = (magnitude - dead_zone) / (1.0 - dead_zone)
    curved = (1.0 - expo) * scaled + expo * scaled**3
    return math.copysign(curved, value)


class TeleopMapping:
    """Device readings to dual-arm commands (see the module).

    Args:
        config: limits, shaping and the deadman's release behaviour.
    """

    def __init__(self, config: TeleopMappingConfig | None = None) -> None:
        self.config = config or TeleopMappingConfig()
        yaw = math.radians(self.config.frame_yaw_deg)
        self._rotation = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        self._held_fz = {side: 0.0 for side in ARM_SIDES}

    def reset(self) -> None:
        """Forget the held forces (a new session starts with the pads lifted)."""
        self._held_fz = {side: 0.0 for side in ARM_SIDES}

    def command(self, reading: TeleopReading) -> DualArmCommand:
        """The command of one reading."""
        left, right = (self._pad(side, reading.pad(side), reading.analog) for side in ARM_SIDES)
        return DualArmCommand(left, right)

    def _pad(self, side: str, pad: PadInput, analog: bool) -> ArmCommand:
        cfg = self.config
        if not pad.enabled:
            fz = self._held_fz[side] if cfg.release == "hold" else 0.0
            self._held_fz[side] = fz
            return ArmCommand(fz=fz)
        if analog:
            x, y, yaw = (shape_axis(v, cfg.dead_zone, cfg.expo) for v in pad.twist)
            press = shape_axis(pad.press, cfg.dead_zone, 0.0)
        else:
            x, y, yaw = pad.twist
            press = pad.press
        vx, vy = self._rotation @ np.array([x, y]) * cfg.max_linear_speed
        fz = press * cfg.max_force_n
        self._held_fz[side] = fz
        return ArmCommand(
            vx=float(np.clip(vx, -cfg.max_linear_speed, cfg.max_linear_speed)),
            vy=float(np.clip(vy, -cfg.max_linear_speed, cfg.max_linear_speed)),
            wz=yaw * cfg.max_angular_speed,
            fz=fz,
        )


class OperatorPolicy:
    """A coarse policy whose action is the operator's latest command.

    Implements :class:`~control.policies.base.CoarsePolicy`, so the tree's coarse leaf passes
    the operator's command through the same controller (safety filter, smoothers) and Safety
    branch as a policy's. The operator's loop calls :meth:`offer` every tick, whether or not the
    leaf is active; the leaf's :meth:`act` returns what was offered last (before any offer: stay
    still with the pads lifted).
    """

    def __init__(self) -> None:
        self.command = DualArmCommand()

    def offer(self, command: DualArmCommand) -> None:
        """The operator's command of this tick."""
        self.command = command

    def reset(self) -> None:  # noqa: D102
        """Nothing to forget: the operator's command stands."""

    def act(self, observation: CoarseObservation) -> DualArmCommand:  # noqa: D102
        return self.command
