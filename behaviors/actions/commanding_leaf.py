"""The common shape of the leaves that command the arms.

Leaves do not drive the arms directly: each asks for a command by writing a
:class:`CommandRequest` to ``/command/request``, and ``SendArmCommand`` (the last child of the
root) passes the one request of the tick through the :class:`~control.controller.
DualArmController` and sends the safe result. So the controller (safety filter and smoothers)
steps exactly once per tick, whichever leaf is active, and a leaf that is stopped can leave the
arms safe without overriding the leaf that took over: in ``terminate()`` it files its safe
command as a *fallback* request, which only applies if no active leaf asked for anything in the
same tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import py_trees

from behaviors import keys
from hardware.interfaces import ArmCommand, DualArmCommand

Status = py_trees.common.Status


@dataclass(frozen=True)
class CommandRequest:
    """A leaf's request for this tick's command.

    Attributes:
        command: the requested (unfiltered) dual-arm command.
        source: the name of the requesting leaf.
        phase: the phase the leaf belongs to (``coarse``, ``handoff``, ``servo``, ``done``,
            ``safety``).
        fallback: True for a stopped leaf's safe command, which an active request overrides.
        grasp_span: while both pads grasp, the (closest, farthest) pad distance the grasped
            fabric allows, m (see :func:`control.grasp_span.grasp_span`); None keeps the safety
            filter's band around the distance at which the grasp began.
    """

    command: DualArmCommand
    source: str
    phase: str
    fallback: bool = False
    grasp_span: tuple[float, float] | None = None


def hold(command: DualArmCommand | None) -> DualArmCommand:
    """Zero twists, keeping the desired forces of ``command`` (none: hover)."""
    if command is None:
        return DualArmCommand()
    return DualArmCommand(ArmCommand(fz=command.left.fz), ArmCommand(fz=command.right.fz))


LIFT = DualArmCommand()  # zero twists, F_z^d = 0: both pads lift to hover height in place


class CommandingLeaf(py_trees.behaviour.Behaviour):
    """A leaf that requests arm commands; its default safe command holds still.

    Subclasses call :meth:`request` in ``update()``; the safe command filed on
    ``terminate()`` is :meth:`safe_command` (zero twists with the last requested forces, i.e.
    hold; leaves that end with the pads in the air override it to lift).

    Args:
        name: the node's name.
        phase: the phase this leaf drives.
        reads: further keys the leaf reads.
        writes: further keys the leaf writes.
    """

    def __init__(
        self,
        name: str,
        phase: str,
        reads: tuple[keys.Key, ...] = (),
        writes: tuple[keys.Key, ...] = (),
    ) -> None:
        super().__init__(name)
        self.phase = phase
        self.last_request: DualArmCommand | None = None
        self.blackboard = keys.attach(
            self, reads=(keys.ARMS, *reads), writes=(keys.REQUEST, *writes)
        )

    def request(
        self, command: DualArmCommand, grasp_span: tuple[float, float] | None = None
    ) -> None:
        """Ask for ``command`` this tick (with the grasped fabric's pad-distance span, if any)."""
        self.last_request = command
        request = CommandRequest(command, self.name, self.phase, grasp_span=grasp_span)
        keys.write(self.blackboard, keys.REQUEST, request)

    def safe_command(self) -> DualArmCommand:
        """The command that leaves the arms safe when this leaf stops."""
        return hold(self.last_request)

    def terminate(self, new_status: Status) -> None:  # noqa: D102
        pending = keys.read(self.blackboard, keys.REQUEST)
        if self.last_request is not None and (pending is None or pending.fallback):
            safe = CommandRequest(self.safe_command(), self.name, self.phase, fallback=True)
            keys.write(self.blackboard, keys.REQUEST, safe)
        self.last_request = None
