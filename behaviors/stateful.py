"""Nodes whose memory spans ticks only while they are ticked on every tick.

py_trees does not tell a node that it was skipped: a guard behind a failing guard in a sequence,
or every node of a phase below the one in charge, simply is not ticked, and keeps whatever it
knew. A hysteresis switch that was on when its phase was left would judge the next entry
against its *leave* threshold, and a convergence count would resume where it stopped. Nodes
that remember derive from :class:`StatefulBehaviour`, which compares the tree's tick index
(``/time/tick``, written by ``ReadArms``) with the index of its own previous tick and forgets
everything before a tick that does not directly follow it.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Iterator

import py_trees

from behaviors import keys


class StatefulBehaviour(py_trees.behaviour.Behaviour):
    """A behaviour that calls :meth:`reset` before any tick that does not follow its last one.

    A gap of one or more ticks, a new target (the tick index restarts at 0) and a tick without
    a tick index on the blackboard (a node ticked outside a tree) all start it afresh.

    Args:
        name: the node's name.
    """

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.last_tick: int | None = None
        self._ticks = keys.attach(self, reads=(keys.TICK,))

    @abstractmethod
    def reset(self) -> None:
        """Forget everything remembered from earlier ticks."""

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:  # noqa: D102
        index = keys.read(self._ticks, keys.TICK)
        if index is None or self.last_tick is None or index != self.last_tick + 1:
            self.reset()
        self.last_tick = index
        yield from super().tick()
