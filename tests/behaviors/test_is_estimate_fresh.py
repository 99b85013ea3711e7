from behavior_fakes import estimate, tick, writer
from py_trees.common import Status

from behaviors import keys
from behaviors.conditions.is_estimate_fresh import IsEstimateFresh
from behaviors.config import GuardThresholds

S, F = Status.SUCCESS, Status.FAILURE


def test_crosses_both_thresholds_with_hysteresis():
    bb = writer()
    keys.write(bb, keys.ESTIMATE, estimate())
    guard = IsEstimateFresh(GuardThresholds().estimate_age_s)  # on at 0.25 s, off above 0.5 s
    script = [
        (0.8, F),
        (0.3, F),
        (0.25, S),
        (0.45, S),  # a couple of dropped updates: still fresh
        (0.5, S),
        (0.55, F),
        (0.3, F),  # not fresh again until the enter threshold
        (0.05, S),
    ]
    for age, expected in script:
        keys.write(bb, keys.ESTIMATE_AGE, age)
        tick(guard, bb)
        assert guard.status == expected, (age, guard.feedback_message)


def test_no_estimate_is_never_fresh():
    bb = writer()
    keys.write(bb, keys.ESTIMATE, None)
    keys.write(bb, keys.ESTIMATE_AGE, 0.0)
    guard = IsEstimateFresh(GuardThresholds().estimate_age_s)
    tick(guard, bb)
    assert guard.status == F
