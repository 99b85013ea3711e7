"""Targets at the edge of the camera's view, camera in the loop: no phase stalls for minutes.

Each target puts the flat panel 2 mm inside the margin that random targets keep, in a random
direction from the view's centre, at a random yaw. A handoff that cannot grasp gives up within its
bounded attempts (``tree.handoff``) and says why; the episode never sits in the handoff phase
for longer than those attempts allow.
"""

import math

import numpy as np
import pytest

from app.config import RunConfig, TargetConfig, TaskConfig
from app.run_episode import run_episode
from app.task import TargetPose, fits_in_view
from perception.template import default_template


def edge_targets(count: int, seed: int) -> list[TargetPose]:
    """Targets whose panel lies 2 mm inside the target margin on the side it was pushed to."""
    config, template = RunConfig(), default_template()
    view, margin = config.view, config.task.target_margin_m
    centre = np.array([(view.x_min + view.x_max) / 2, (view.y_min + view.y_max) / 2])
    rng = np.random.default_rng(seed)
    targets = []
    while len(targets) < count:
        yaw, angle = rng.uniform(-180.0, 180.0), rng.uniform(0.0, 2 * math.pi)
        direction = np.array([math.cos(angle), math.sin(angle)])
        if not fits_in_view(template, TargetPose(*centre, yaw), view, margin):
            continue
        inside, outside = 0.0, 1.0
        for _ in range(30):  # bisect the largest offset that still fits
            middle = (inside + outside) / 2
            pose = TargetPose(*(centre + middle * direction), yaw)
            if fits_in_view(template, pose, view, margin):
                inside = middle
            else:
                outside = middle
        pose = TargetPose(*(centre + (inside - 0.002) * direction), yaw)
        assert fits_in_view(template, pose, view, margin)
        targets.append(pose)
    return targets


def longest_stint(result, phase: str) -> float:
    longest = start = 0.0
    previous = None
    for point in result.trace:
        if point.phase == phase and previous != phase:
            start = point.time_s
        if point.phase == phase:
            longest = max(longest, point.time_s - start)
        previous = point.phase
    return longest


@pytest.mark.slow
@pytest.mark.parametrize("index", range(3))
def test_an_edge_of_view_target_never_stalls_in_the_handoff(index):
    pose = edge_targets(3, seed=7)[index]
    task = TaskConfig(seed=index, targets=[TargetConfig(pose.x, pose.y, pose.yaw_deg)])
    config = RunConfig(task=task)  # the learned estimator: the camera in the loop
    result = run_episode(config)
    handoff = config.tree.handoff
    bound = handoff.max_attempts * handoff.attempt_timeout_s
    assert longest_stint(result, "handoff") <= bound, result.summary()
    assert result.ended_by in ("done", "timeout") and result.safety_fault == ""
    for stall in result.stalls:  # every give-up names its phase and why
        assert "handoff:" in stall and ("attempts failed" in stall or "no distinct" in stall)
