"""The common shape of the threshold guards: one scalar from the blackboard, one hysteresis."""

from __future__ import annotations

from abc import abstractmethod

import py_trees

from behaviors import keys
from behaviors.config import Hysteresis
from behaviors.stateful import StatefulBehaviour

Status = py_trees.common.Status


class HysteresisGuard(StatefulBehaviour):
    """A condition that is SUCCESS while its hysteresis switch is on, FAILURE otherwise.

    Subclasses name the keys they read (``READS``), the quantity and its unit, and compute the
    value from the blackboard; a value of None (no data yet) turns the switch off. The switch is
    off again after any tick on which the guard was not evaluated, so entering a phase is always
    judged against the *enter* threshold.

    Args:
        name: the node's name.
        hysteresis: enter/leave thresholds.
    """

    READS: tuple[keys.Key, ...] = ()
    QUANTITY = "value"
    UNIT = ""

    def __init__(self, name: str, hysteresis: Hysteresis) -> None:
        super().__init__(name)
        self.hysteresis = hysteresis
        self.active = False
        self.blackboard = keys.attach(self, reads=self.READS)

    def reset(self) -> None:  # noqa: D102
        self.active = False

    @abstractmethod
    def value(self) -> float | None:
        """The guarded quantity now, or None when there is nothing to judge yet."""

    def update(self) -> Status:  # noqa: D102
        value = self.value()
        if value is None:
            self.active = False
            self.feedback_message = f"no {self.QUANTITY} yet"
            return Status.FAILURE
        threshold = self.hysteresis.threshold(self.active)
        self.active = self.hysteresis.update(self.active, value)
        relation = ">=" if self.hysteresis.above else "<="
        verdict = "holds" if self.active else "fails"
        limit = f"{relation} {threshold:.4g}{self.UNIT}"
        self.feedback_message = f"{self.QUANTITY}={value:.4g}{self.UNIT} {limit}: {verdict}"
        return Status.SUCCESS if self.active else Status.FAILURE
