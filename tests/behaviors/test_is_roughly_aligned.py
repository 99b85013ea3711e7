from behavior_fakes import estimate, tick, writer
from py_trees.common import Status

from behaviors import keys
from behaviors.conditions.is_roughly_aligned import IsRoughlyAligned
from behaviors.config import GuardThresholds

S, F = Status.SUCCESS, Status.FAILURE


def test_crosses_both_thresholds_with_hysteresis():
    bb = writer()
    guard = IsRoughlyAligned(GuardThresholds().alignment_m)  # on at 0.05 m, off above 0.06 m
    script = [
        (0.20, F),
        (0.051, F),
        (0.05, S),
        (0.058, S),  # inside the band: stays on
        (0.06, S),
        (0.0601, F),
        (0.055, F),  # inside the band: stays off
        (0.01, S),
    ]
    for error, expected in script:
        keys.write(bb, keys.ESTIMATE, estimate(error=error))
        tick(guard, bb)
        assert guard.status == expected, (error, guard.feedback_message)
        assert "‖ē‖" in guard.feedback_message
