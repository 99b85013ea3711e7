from app.cli import main
from app.config import RunConfig
from app.evaluation.expert_trials import handoff_reached
from perception.metrics import place_mesh, target_mesh

THRESHOLDS = RunConfig().tree.thresholds


def test_handoff_needs_both_flatness_and_a_small_mean_error(template):
    target = target_mesh(template, 0.1, 0.0, 0.5)
    assert handoff_reached(place_mesh(template.vertices, 0.14, 0.0, 0.5), target, THRESHOLDS)
    assert not handoff_reached(place_mesh(template.vertices, 0.16, 0.0, 0.5), target, THRESHOLDS)
    raised = place_mesh(template.vertices, 0.1, 0.0, 0.5)
    raised[: template.n_vertices // 10, 2] = 0.02  # 10 % of the panel stands up
    assert not handoff_reached(raised, target, THRESHOLDS)


def test_the_handoff_condition_follows_the_tree_thresholds(capsys):
    argv = ["expert-trials", "--episodes", "13", "--timeout", "1"]
    assert main([*argv, "--set", "tree.thresholds.alignment_m.enter=0.04"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(" #  neck")
    assert out[1].split()[:3] == ["13", "180", "13"]  # protocol trial 13: neckline 180°, seed 13
    assert out[-1].startswith("handoff (Φ ≥ 0.95, ‖ē‖ ≤ 0.04 m) within 1 s: ")


def test_expert_trials_rejects_unknown_episodes(capsys):
    assert main(["expert-trials", "--episodes", "20"]) == 2
    assert "--episodes must lie in 0..19" in capsys.readouterr().err
