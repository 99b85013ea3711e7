"""Whole episodes of the real stack to their end: simulator, estimator, expert, tree, controller.

The oracle episodes use seeds whose episodes take seconds; the learned-estimator episode (the
camera in the loop) is ``slow``.
"""

import pytest

from app.config import RunConfig, TaskConfig
from app.run_episode import run_episode
from perception.estimator import OracleConfig


def phases_in_order(result) -> list[str]:
    """The commanding phases in the order they took over, repeats collapsed."""
    phases: list[str] = []
    for point in result.trace:
        if not phases or phases[-1] != point.phase:
            phases.append(point.phase)
    return phases


def assert_done_on_target(result, max_error_m: float) -> None:
    assert result.ended_by == "done", result.summary()
    assert result.safety_fault == ""
    assert result.terminal_error_m <= max_error_m, result.summary()
    phases = phases_in_order(result)
    assert phases[0] == "coarse" and phases[-1] == "done", phases
    assert "servo" in phases and phases.index("servo") < len(phases) - 1, phases
    assert "done" not in phases[:-1] and "safety" not in phases, phases
    (check,) = result.placements  # checked once with the pads home, and confirmed
    assert check.endswith("confirmed"), check


@pytest.mark.parametrize("seed", [3, 6])
def test_an_oracle_episode_ends_done_converged_on_its_target(seed):
    result = run_episode(RunConfig(estimator=OracleConfig(), task=TaskConfig(seed=seed)))
    assert_done_on_target(result, max_error_m=0.005)
    assert result.converged


@pytest.mark.slow
def test_an_episode_with_the_camera_in_the_loop_ends_done():
    result = run_episode(RunConfig(task=TaskConfig(seed=6)))  # the default learned estimator
    assert_done_on_target(result, max_error_m=0.02)


@pytest.mark.slow  # about 12 min on 2 cores: 400 samples of the panel and 40 epochs
def test_a_panel_rtff_never_trained_on_converges_after_train_gat_template(tmp_path):
    from pathlib import Path

    from app.cli import main
    from app.config import PanelConfig
    from perception.learned_estimator_config import LearnedEstimatorConfig

    panel = Path(__file__).parents[2] / "benchmarks" / "panels" / "kimono_front.json"
    data, out = tmp_path / "data", tmp_path / "run"
    argv = ["train-gat", "--template", str(panel), "--data", str(data), "--out", str(out)]
    fine_tune = ["--samples", "400", "--epochs", "40", "--lr", "5e-4", "--lr-schedule", "cosine"]
    assert main([*argv, *fine_tune, "--no-progress"]) == 0
    estimator = LearnedEstimatorConfig(checkpoint=out / "best.safetensors")
    config = RunConfig(panel=PanelConfig(template=panel), estimator=estimator)
    assert_done_on_target(run_episode(config), max_error_m=0.02)
