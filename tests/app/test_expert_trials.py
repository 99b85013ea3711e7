import numpy as np
import pytest

from app.cli import main
from app.expert_trials import (
    TrialProtocol,
    handoff_reached,
    protocol_episodes,
    sample_targets,
)
from perception.metrics import place_mesh, target_mesh


def test_targets_keep_the_whole_panel_inside_the_field_of_view(template):
    poses = sample_targets(template, 200, seed=3, field_of_view=(0.5, 0.4), margin=0.05)
    yaws = np.array([yaw for _, _, yaw in poses])
    assert yaws.min() < -2.5 and yaws.max() > 2.5  # any yaw
    for pose in poses:
        xy = target_mesh(template, *pose)[:, :2]
        assert np.all(np.abs(xy[:, 0]) <= 0.45 + 1e-9) and np.all(np.abs(xy[:, 1]) <= 0.35 + 1e-9)
    spread = np.array([(x, y) for x, y, _ in poses])
    assert np.ptp(spread[:, 0]) > 0.2 and np.ptp(spread[:, 1]) > 0.05  # anywhere it fits


def test_a_field_of_view_too_small_for_the_panel_is_refused(template):
    with pytest.raises(ValueError, match="does not fit the field of view"):
        sample_targets(template, 1, seed=0, field_of_view=(0.3, 0.2), margin=0.05)


def test_the_protocol_pairs_every_orientation_and_seed_with_its_own_target(template):
    episodes = protocol_episodes(template, TrialProtocol())
    assert len(episodes) == 20
    assert {(e.neckline_deg, e.wrinkle_seed) for e in episodes} == {
        (n, s) for n in (0.0, 90.0, 180.0, 270.0) for s in range(5)
    }
    assert len({e.target for e in episodes}) == 20
    assert protocol_episodes(template, TrialProtocol()) == episodes  # pre-sampled: seeded


def test_handoff_needs_both_flatness_and_a_small_mean_error(template):
    protocol = TrialProtocol()
    target = target_mesh(template, 0.1, 0.0, 0.5)
    assert handoff_reached(place_mesh(template.vertices, 0.14, 0.0, 0.5), target, protocol)
    assert not handoff_reached(place_mesh(template.vertices, 0.16, 0.0, 0.5), target, protocol)
    raised = place_mesh(template.vertices, 0.1, 0.0, 0.5)
    raised[: template.n_vertices // 10, 2] = 0.02  # 10 % of the panel stands up
    assert not handoff_reached(raised, target, protocol)


def test_expert_trials_command_prints_a_row_and_the_summary(capsys):
    assert main(["expert-trials", "--episodes", "13", "--max-time", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(" #  neck")
    assert out[1].split()[:3] == ["13", "180", "3"]
    assert out[-1].startswith("handoff (Φ ≥ 0.95, ‖ē‖ ≤ 0.05 m) within 1 s: ")


def test_expert_trials_rejects_unknown_episodes(capsys):
    assert main(["expert-trials", "--episodes", "20"]) == 2
    assert "--episodes must lie in 0..19" in capsys.readouterr().err
