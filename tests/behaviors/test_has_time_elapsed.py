import pytest
from behavior_fakes import tick, writer
from py_trees.common import Status

from behaviors import keys
from behaviors.conditions.has_time_elapsed import HasTimeElapsed


def test_succeeds_once_the_duration_has_passed_since_the_first_tick():
    bb = writer()
    guard = HasTimeElapsed(1.0)
    statuses = []
    for now in (10.0, 10.5, 10.95, 11.0, 12.0):
        keys.write(bb, keys.TIME, now)
        tick(guard, bb)
        statuses.append(guard.status)
    F, S = Status.FAILURE, Status.SUCCESS
    assert statuses == [F, F, F, S, S]


def test_rejects_a_non_positive_duration():
    with pytest.raises(ValueError, match="duration_s"):
        HasTimeElapsed(0.0)
