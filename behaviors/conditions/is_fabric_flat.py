"""Guard ``IsFabricFlat``: flatness Φ ≥ ε_Φ, with hysteresis."""

from __future__ import annotations

from behaviors import keys
from behaviors.conditions.hysteresis_guard import HysteresisGuard
from behaviors.config import Hysteresis


class IsFabricFlat(HysteresisGuard):
    """SUCCESS while the estimated flatness Φ is above its threshold.

    Blackboard: reads ``/fabric/estimate``.

    Args:
        hysteresis: thresholds on Φ (default config: on at 0.95, off below 0.93).
        name: the node's name.
    """

    READS = (keys.ESTIMATE,)
    QUANTITY = "Φ"

    def __init__(self, hysteresis: Hysteresis, name: str = "IsFabricFlat") -> None:
        super().__init__(name, hysteresis)

    def value(self) -> float | None:  # noqa: D102
        estimate = keys.read(self.blackboard, keys.ESTIMATE)
        return None if estimate is None else estimate.flatness
