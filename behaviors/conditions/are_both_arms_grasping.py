"""Guard ``AreBothArmsGrasping``: F_z,L ≥ F_z^g and F_z,R ≥ F_z^g, with hysteresis."""

from __future__ import annotations

from behaviors import keys
from behaviors.conditions.hysteresis_guard import HysteresisGuard
from behaviors.config import Hysteresis


class AreBothArmsGrasping(HysteresisGuard):
    """SUCCESS while both pads press with at least the grasp force.

    The guarded value is the smaller of the two vertical contact forces, so both pads must reach
    the enter force to switch on, and either dropping below the leave force switches off.

    Blackboard: reads ``/arms/state``.

    Args:
        hysteresis: thresholds on min(F_z,L, F_z,R) in N (default config: on at 2.5, off
            below 2.0).
        name: the node's name.
    """

    READS = (keys.ARMS,)
    QUANTITY = "min F_z"
    UNIT = " N"

    def __init__(self, hysteresis: Hysteresis, name: str = "AreBothArmsGrasping") -> None:
        super().__init__(name, hysteresis)

    def value(self) -> float | None:  # noqa: D102
        arms = keys.read(self.blackboard, keys.ARMS)
        return None if arms is None else min(arms.left.fz, arms.right.fz)
