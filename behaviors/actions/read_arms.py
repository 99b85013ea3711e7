"""Leaf ``ReadArms`` (in ``Sense2BB``): the tick's time and index, the arm states, the e-stop."""

from __future__ import annotations

from collections.abc import Callable

import py_trees

from behaviors import keys
from hardware.interfaces import DualArm

Status = py_trees.common.Status


class ReadArms(py_trees.behaviour.Behaviour):
    """Write the current time, the tick index, the arm states and the e-stop to the blackboard.

    The tick index counts the ticks since the task's target was set (a new target restarts it
    at 0), so nodes that remember across ticks can tell a continuous run of ticks from a gap
    (:class:`~behaviors.stateful.StatefulBehaviour`). Always SUCCESS.

    Blackboard: reads ``/task/target``; writes ``/time/now``, ``/time/tick``, ``/arms/state``,
    ``/safety/estop``.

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
        self.tick_index = -1
        self.target = None
        self.blackboard = keys.attach(
            self, reads=(keys.TARGET,), writes=(keys.TIME, keys.TICK, keys.ARMS, keys.ESTOP)
        )

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.arms = kwargs["arms"]
        self.clock = kwargs["clock"]
        self.estop = kwargs.get("estop") or self.estop
        self.tick_index, self.target = -1, None

    def update(self) -> Status:  # noqa: D102
        now = float(self.clock())
        state = self.arms.read()
        pressed = bool(self.estop())
        target = keys.read(self.blackboard, keys.TARGET)
        self.tick_index = 0 if target is not self.target else self.tick_index + 1
        self.target = target
        keys.write(self.blackboard, keys.TIME, now)
        keys.write(self.blackboard, keys.TICK, self.tick_index)
        keys.write(self.blackboard, keys.ARMS, state)
        keys.write(self.blackboard, keys.ESTOP, pressed)
        self.feedback_message = (
            f"t={now:.2f} s, F_z=({state.left.fz:.1f}, {state.right.fz:.1f}) N"
            + (", E-STOP" if pressed else "")
        )
        return Status.SUCCESS
