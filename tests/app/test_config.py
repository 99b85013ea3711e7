from dataclasses import replace
from pathlib import Path

import pytest

from app.cli import main
from app.config import SHIPPED_CHECKPOINT, RunConfig
from app.config_files import ConfigError, dump, load_config, packaged_config, parse_override
from app.run_episode import run_episode
from control.policies.expert import ExpertConfig
from perception.estimator import OracleConfig
from perception.learned_estimator_config import LearnedEstimatorConfig


def test_the_packaged_default_is_make_run():
    config = load_config()
    assert isinstance(config.estimator, LearnedEstimatorConfig)
    assert config.estimator.checkpoint == SHIPPED_CHECKPOINT
    assert config.recording.path == Path("runs/episode_seed0.rrd")
    assert config == replace(RunConfig(), recording=config.recording)
    assert load_config(packaged_config()) == config


def test_derived_values_follow_the_control_rate_and_the_view():
    config = load_config(overrides=[("control_rate_hz", 25.0)])
    assert config.controller.safety.control_period == pytest.approx(0.04)
    assert config.controller.smoother.control_rate_hz == 25.0
    assert config.coarse.control_period == pytest.approx(0.04)
    workspace = config.controller.safety.workspace
    assert config.coarse.workspace == (
        workspace.x_min,
        workspace.x_max,
        workspace.y_min,
        workspace.y_max,
    )
    wider = load_config(overrides=[("controller.safety.camera_view.x_max", 0.55)])
    assert wider.coarse.workspace[1] == pytest.approx(0.52) and wider.view.x_max == 0.55
    assert load_config(overrides=[("task.seed", 7)]).recording.path.name == "episode_seed7.rrd"


def test_a_dotted_override_reaches_the_cell_and_changes_the_run():
    short = [("estimator.type", "oracle"), ("task.timeout_s", 0.5), ("recording.path", None)]
    base = load_config(overrides=short)
    changed = load_config(overrides=[*short, ("cell.initial_state.pinch_radius_m", 0.03)])
    assert changed.cell.initial_state.pinch_radius_m == 0.03
    assert base.cell.initial_state.pinch_radius_m == 0.02
    assert run_episode(base).initial_error_m != run_episode(changed).initial_error_m


def test_switching_a_choice_starts_it_from_the_new_kind():
    config = load_config(overrides=[("estimator.type", "oracle"), ("estimator.noise_std_m", 0.001)])
    assert config.estimator == OracleConfig(noise_std_m=0.001)
    assert isinstance(config.coarse, ExpertConfig)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ([("tree.thresholds.flatnes.enter", 0.9)], "tree.thresholds.flatnes: unknown key"),
        ([("task.seed", "abc")], "task.seed: 'abc' is not a valid int"),
        ([("task.timeout_s", -1.0)], "task: timeout_s must be finite and > 0, got -1.0"),
        (
            [("tree.thresholds.flatness.leave", 0.99)],
            "tree.thresholds.flatness: leave must be <= enter",
        ),
        ([("estimator.type", "magic")], "estimator.type: unknown kind 'magic'; known: learned"),
        ([("cell.fabric", "silk")], "cell: fabric: unknown material"),
        ([("controller.safety.control_period", 0.1)], "follows from control_rate_hz"),
        ([("task", 3)], "task: 3 is not a valid"),
        ([("estimator_rate_hz", 40.0)], "estimator_rate_hz (40.0) must not exceed"),
    ],
)
def test_bad_keys_types_and_values_fail_with_one_line_naming_the_key(overrides, message):
    with pytest.raises(ConfigError) as error:
        load_config(overrides=overrides)
    assert message in str(error.value)
    assert "\n" not in str(error.value)


def test_a_derived_value_equal_to_what_it_follows_from_is_accepted():
    config = load_config(overrides=[("controller.safety.control_period", 0.05)])
    assert config.controller.safety.control_period == 0.05


def test_the_resolved_config_round_trips_through_its_yaml(tmp_path):
    config = load_config(overrides=[("task.seed", 4), ("tree.thresholds.flatness.enter", 0.96)])
    path = tmp_path / "resolved.yaml"
    path.write_text(dump(config))
    assert load_config(path) == config


def test_config_files_and_overrides_are_checked(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("- a list\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        load_config(bad)
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        parse_override("no-equals-sign")
    assert parse_override("a.b=[1, 2]") == ("a.b", [1, 2])


def test_rtff_config_show_prints_the_resolved_tree(capsys):
    argv = ["config", "show", "--seed", "5", "--estimator", "oracle"]
    assert main([*argv, "--set", "tree.thresholds.flatness.enter=0.97"]) == 0
    out = capsys.readouterr().out
    assert "seed: 5" in out and "type: oracle" in out and "enter: 0.97" in out
    assert main(["config", "show", "--set", "tree.bogus=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rtff: error: tree.bogus: unknown key") and "\n" not in err


def test_the_default_panel_gets_its_own_checkpoint_any_other_the_any_panel_one():
    from app.config import SHIPPED_ANY_PANEL_CHECKPOINT, PanelConfig, shipped_checkpoint
    from perception.template import default_panel_path

    assert SHIPPED_ANY_PANEL_CHECKPOINT.is_file()
    assert shipped_checkpoint(PanelConfig()) == SHIPPED_CHECKPOINT
    assert shipped_checkpoint(PanelConfig(template=default_panel_path())) == SHIPPED_CHECKPOINT
    assert shipped_checkpoint(PanelConfig(scale=0.8)) == SHIPPED_ANY_PANEL_CHECKPOINT
    other = PanelConfig(template=Path("my_sleeve.dxf"))
    assert RunConfig(panel=other).estimator.checkpoint == SHIPPED_ANY_PANEL_CHECKPOINT
    given = load_config(overrides=[("panel.scale", 0.8), ("estimator.checkpoint", "mine.st")])
    assert given.estimator.checkpoint == Path("mine.st")
