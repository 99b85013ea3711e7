"""Leaf ``ReadArms`` (in ``Sense2BB``): time, tick index, arm states, e-stop, hardware fault."""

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
    (:class:`~behaviors.stateful.StatefulBehaviour`). A read that raises (a dropped link)
    keeps the last state, which then ages until the Safety branch's age limit stops the robot
    (None, and so an immediate stop, when there has been none); an e-stop that cannot be read
    counts as pressed. The hardware's own fault (a real cell's lost link or controller fault) is
    written as it is reported, '' while there is none; one that cannot be read is a fault. Always
    SUCCESS.

    Blackboard: reads ``/task/target``; writes ``/time/now``, ``/time/tick``, ``/arms/state``,
    ``/safety/estop``, ``/safety/hardware_fault``.

    Setup keyword arguments:
        arms: the :class:`~hardware.interfaces.DualArm`.
        clock: returns the current time in seconds (sim time in simulation).
        estop: optional; returns whether the emergency stop is pressed (default: never).
        hardware_fault: optional; returns the hardware's fault, '' while there is none (default:
            never a fault).
    """

    def __init__(self, name: str = "ReadArms") -> None:
        super().__init__(name)
        self.arms: DualArm | None = None
        self.clock: Callable[[], float] | None = None
        self.estop: Callable[[], bool] = lambda: False
        self.hardware_fault: Callable[[], str] = lambda: ""
        self.tick_index = -1
        self.target = None
        self.state = None
        self.blackboard = keys.attach(
            self,
            reads=(keys.TARGET,),
            writes=(keys.TIME, keys.TICK, keys.ARMS, keys.ESTOP, keys.HARDWARE_FAULT),
        )

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.arms = kwargs["arms"]
        self.clock = kwargs["clock"]
        self.estop = kwargs.get("estop") or self.estop
        self.hardware_fault = kwargs.get("hardware_fault") or self.hardware_fault
        self.tick_index, self.target, self.state = -1, None, None

    def update(self) -> Status:  # noqa: D102
        now = float(self.clock())
        failure = ""
        try:
            self.state = self.arms.read()
        except Exception as error:  # the Safety branch judges the ageing state
            failure = f", arm read failed ({type(error).__name__}: {error})"
        try:
            pressed = bool(self.estop())
        except Exception as error:
            pressed, failure = True, f"{failure}, e-stop unreadable ({type(error).__name__})"
        try:
            hardware = str(self.hardware_fault())
        except Exception as error:
            hardware = f"hardware fault unreadable ({type(error).__name__}: {error})"
        state = self.state
        target = keys.read(self.blackboard, keys.TARGET)
        self.tick_index = 0 if target is not self.target else self.tick_index + 1
        self.target = target
        keys.write(self.blackboard, keys.TIME, now)
        keys.write(self.blackboard, keys.TICK, self.tick_index)
        keys.write(self.blackboard, keys.ARMS, state)
        keys.write(self.blackboard, keys.ESTOP, pressed)
        keys.write(self.blackboard, keys.HARDWARE_FAULT, hardware)
        forces = (
            "no arm state"
            if state is None
            else f"F_z=({state.left.fz:.1f}, {state.right.fz:.1f}) N"
        )
        self.feedback_message = (
            f"t={now:.2f} s, {forces}"
            + (", E-STOP" if pressed else "")
            + (f", {hardware}" if hardware else "")
            + failure
        )
        return Status.SUCCESS
