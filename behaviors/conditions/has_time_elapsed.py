"""Guard ``HasTimeElapsed``: a fixed duration of (sim) time has passed since the first tick."""

from __future__ import annotations

import py_trees

from behaviors import keys
from behaviors.stateful import StatefulBehaviour

Status = py_trees.common.Status


class HasTimeElapsed(StatefulBehaviour):
    """SUCCESS once ``duration_s`` has passed since this guard began to be ticked.

    It ends the coarse-only episode of the ablation "w/o VS". Time is the tick time on the
    blackboard (sim time in simulation), not the wall clock. The clock starts again after a tick
    on which it was not evaluated and with each new target.

    Blackboard: reads ``/time/now``.

    Args:
        duration_s: the duration, s.
        name: the node's name.
    """

    def __init__(self, duration_s: float, name: str = "HasTimeElapsed") -> None:
        super().__init__(name)
        if not duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {duration_s}")
        self.duration_s = duration_s
        self.start: float | None = None
        self.blackboard = keys.attach(self, reads=(keys.TIME,))

    def reset(self) -> None:  # noqa: D102
        self.start = None

    def update(self) -> Status:  # noqa: D102
        now = keys.read(self.blackboard, keys.TIME)
        if self.start is None:
            self.start = now
        elapsed = now - self.start
        done = elapsed >= self.duration_s
        self.feedback_message = f"{elapsed:.2f} s of {self.duration_s:.2f} s"
        return Status.SUCCESS if done else Status.FAILURE
