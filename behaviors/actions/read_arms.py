"""Leaf ``ReadArms`` (in ``Sense2BB``): the tick's time, both arms' states and the e-stop."""

from __future__ import annotations

from collections.abc import Callable

import py_trees

from behaviors import keys
from hardware.interfaces import DualArm

Status = py_trees.common.Status


class ReadArms(py_trees.behaviour.Behaviour):
    """Write the current time, the arm states and the e-stop state to the blackboard.

    Always SUCCESS.

    Blackboard: writes ``/time/now``, ``/arms/state``, ``/safety/estop``.

    Setup keyword arguments:
        arms: the :class:`~hardware.interfaces.DualArm`.
        clock: returns the current time in seconds (sim time in simulation).
        estop: optional; returns whether the emergency stop is pressed (default: never).
    """

    def __init__(self, name: str = "ReadArms") -> None:
        super().__init__(name)
        self.arms: DualArm | None = None
        self.clock: Callable[[], float] | None = None
        self.estop: Callable[[], bool] = lambda: False
        self.blackboard = keys.attach(self, writes=(keys.TIME, keys.ARMS, keys.ESTOP))

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.arms = kwargs["arms"]
        self.clock = kwargs["clock"]
        self.estop = kwargs.get("estop") or self.estop

    def update(self) -> Status:  # noqa: D102
        now = float(self.clock())
        state = self.arms.read()
        pressed = bool(self.estop())
        keys.write(self.blackboard, keys.TIME, now)
        keys.write(self.blackboard, keys.ARMS, state)
        keys.write(self.blackboard, keys.ESTOP, pressed)
        self.feedback_message = (
            f"t={now:.2f} s, F_z=({state.left.fz:.1f}, {state.right.fz:.1f}) N"
            + (", E-STOP" if pressed else "")
        )
        return Status.SUCCESS
