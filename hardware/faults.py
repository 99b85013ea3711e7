"""When an injected fault is active: the time window shared by every kind of fault.

Faults are injected to test that the running system survives them: the simulated cell's sensor
faults (:mod:`hardware.sim.faults`) and the estimator's (:mod:`perception.estimator_faults`) are
configured the same way, as a list of typed entries, each active from ``start_s`` for
``duration_s`` seconds of the cell's time (sim time in simulation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_TIME_EPSILON_S = 1e-9  # ticks land on multiples of the period up to float rounding


@dataclass(frozen=True)
class FaultWindow:
    """The time a fault is active.

    Attributes:
        start_s: when the fault begins, s since the episode's start.
        duration_s: how long it lasts, s; None: until the episode ends.
    """

    start_s: float = 0.0
    duration_s: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"start_s must be finite and >= 0, got {self.start_s}")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise ValueError(f"duration_s must be finite and > 0 (or null), got {self.duration_s}")

    @property
    def end_s(self) -> float:
        """When the fault clears, s (infinite for a fault that lasts)."""
        return math.inf if self.duration_s is None else self.start_s + self.duration_s

    def active(self, time: float) -> bool:
        """Whether the fault is active at ``time``: from ``start_s`` up to, not at, its end."""
        return self.start_s - _TIME_EPSILON_S <= time < self.end_s - _TIME_EPSILON_S
