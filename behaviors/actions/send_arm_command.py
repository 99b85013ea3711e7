"""Leaf ``SendArmCommand``: the tick's one request through the controller to the arms."""

from __future__ import annotations

import py_trees

from behaviors import keys
from behaviors.actions.commanding_leaf import LIFT, CommandRequest, hold
from control.controller import DualArmController
from hardware.interfaces import DualArm

Status = py_trees.common.Status


class SendArmCommand(py_trees.behaviour.Behaviour):
    """Filter and smooth this tick's request with the DualArmController and send it.

    Runs after ``Tasks`` every tick; the request's grasp span (if any) bounds the pad distance
    while both pads grasp. Without a request (no action leaf asked for anything) the
    arms hold: zero twists with the previously sent forces. The request is consumed, so every
    tick starts without one. Always SUCCESS.

    Only finite commands reach the arms: a request is a
    :class:`~hardware.interfaces.DualArmCommand`, which refuses non-finite values and profiles,
    and so is what the controller returns. On a non-finite arm state the safety filter cannot
    place the limits and stops the twists (``safe stop``), while the Safety branch asks for a
    lift. Should the controller raise (a missing arm state, a smoother failure), both pads are
    lifted in place, without a profile and so at once, the controller starts again from rest,
    and the feedback says why.

    Blackboard: reads ``/arms/state``; writes ``/command/request`` (reset to None),
    ``/command/sent``, ``/episode/phase``.

    Setup keyword arguments:
        arms: the :class:`~hardware.interfaces.DualArm`.
        controller: the :class:`~control.controller.DualArmController`.
    """

    def __init__(self, name: str = "SendArmCommand") -> None:
        super().__init__(name)
        self.arms: DualArm | None = None
        self.controller: DualArmController | None = None
        self.sent = None
        self.blackboard = keys.attach(
            self, reads=(keys.ARMS,), writes=(keys.REQUEST, keys.SENT, keys.PHASE)
        )

    def setup(self, **kwargs) -> None:  # noqa: D102
        self.arms = kwargs["arms"]
        self.controller = kwargs["controller"]
        self.controller.reset()
        keys.write(self.blackboard, keys.REQUEST, None)
        keys.write(self.blackboard, keys.PHASE, "")

    def update(self) -> Status:  # noqa: D102
        request: CommandRequest | None = keys.read(self.blackboard, keys.REQUEST)
        if request is None:
            request = CommandRequest(hold(self.sent), self.name, "idle")
        arms = keys.read(self.blackboard, keys.ARMS)
        kind = "fallback of " if request.fallback else ""
        try:
            step = self.controller.step(request.command, arms, grasp_span=request.grasp_span)
        except Exception as error:  # a fault is the Safety branch's to see, never a crash
            command = LIFT
            self.controller.reset()
            reason = " ".join(str(error).split())
            self.feedback_message = (
                f"{kind}{request.source}: lifted in place, the controller failed "
                f"({type(error).__name__}: {reason})"
            )
        else:
            command = step.command
            self.feedback_message = f"{kind}{request.source}: {step.safety.reason}"
        self.arms.send(command)
        self.sent = command
        keys.write(self.blackboard, keys.SENT, command)
        keys.write(self.blackboard, keys.PHASE, request.phase)
        keys.write(self.blackboard, keys.REQUEST, None)
        return Status.SUCCESS
