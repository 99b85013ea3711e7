"""Guard ``IsRoughlyAligned``: mean alignment error ‖ē‖ ≤ ε_ē, with hysteresis."""

from __future__ import annotations

from behaviors import keys
from behaviors.conditions.hysteresis_guard import HysteresisGuard
from behaviors.config import Hysteresis


class IsRoughlyAligned(HysteresisGuard):
    """SUCCESS while the estimated ‖ē‖ is below its threshold.

    Blackboard: reads ``/fabric/estimate``.

    Args:
        hysteresis: thresholds on ‖ē‖ in metres (default config: on at 0.05, off above 0.06).
        name: the node's name.
    """

    READS = (keys.ESTIMATE,)
    QUANTITY = "‖ē‖"
    UNIT = " m"

    def __init__(self, hysteresis: Hysteresis, name: str = "IsRoughlyAligned") -> None:
        super().__init__(name, hysteresis)

    def value(self) -> float | None:  # noqa: D102
        estimate = keys.read(self.blackboard, keys.ESTIMATE)
        return None if estimate is None else estimate.mean_error_norm
