from behavior_fakes import dual_state, tick, writer
from py_trees.common import Status

from behaviors import keys
from behaviors.conditions.are_both_arms_grasping import AreBothArmsGrasping
from behaviors.config import GuardThresholds

S, F = Status.SUCCESS, Status.FAILURE


def test_both_forces_must_reach_the_grasp_force_and_either_may_drop_it():
    bb = writer()
    guard = AreBothArmsGrasping(GuardThresholds().grasp_force_n)  # on at 2.5 N, off below 2.0 N
    script = [
        (0.0, 0.0, F),
        (3.0, 2.4, F),  # only the left pad grasps
        (2.5, 2.5, S),  # both at F_z^g
        (2.1, 3.0, S),  # left sags into the band: holds
        (2.0, 2.0, S),
        (3.0, 1.9, F),  # right below the leave force: lost
        (2.4, 2.4, F),  # both in the band: stays off
        (2.6, 2.7, S),
    ]
    for left, right, expected in script:
        keys.write(bb, keys.ARMS, dual_state(left, right))
        tick(guard, bb)
        assert guard.status == expected, (left, right, guard.feedback_message)
        assert "F_z" in guard.feedback_message
