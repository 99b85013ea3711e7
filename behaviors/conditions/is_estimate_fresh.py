"""Guard ``IsEstimateFresh``: the fabric estimate is recent enough to act on, with hysteresis."""

from __future__ import annotations

from behaviors import keys
from behaviors.conditions.hysteresis_guard import HysteresisGuard
from behaviors.config import Hysteresis


class IsEstimateFresh(HysteresisGuard):
    """SUCCESS while the fabric estimate's age is below its threshold.

    The visual-servoing and handoff phases act on the mesh in closed loop, so they run only on
    a fresh estimate; the coarse phase is the fallback while it is stale, and the safety branch
    stops the robot when perception is lost altogether.

    Blackboard: reads ``/fabric/estimate``, ``/fabric/estimate_age``.

    Args:
        hysteresis: thresholds on the age in seconds (default config: on at 0.25, off above 0.5).
        name: the node's name.
    """

    READS = (keys.ESTIMATE, keys.ESTIMATE_AGE)
    QUANTITY = "estimate age"
    UNIT = " s"

    def __init__(self, hysteresis: Hysteresis, name: str = "IsEstimateFresh") -> None:
        super().__init__(name, hysteresis)

    def value(self) -> float | None:  # noqa: D102
        if keys.read(self.blackboard, keys.ESTIMATE) is None:
            return None
        return keys.read(self.blackboard, keys.ESTIMATE_AGE)
