import json
import math
from dataclasses import replace

import numpy as np
import pytest

from app.cli import main
from app.commands.run import estimator_overrides
from app.config import RunConfig, TargetConfig, TaskConfig
from app.run_episode import SUMMARY_KEYS, run_episode, run_task
from app.task import sample_target
from perception.estimator import OracleConfig

SHORT = 1.0  # sim seconds: the tree's first phases, not a whole episode


def oracle(**task) -> RunConfig:
    return RunConfig(estimator=OracleConfig(), task=TaskConfig(**task))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("recording") / "episode.rrd"
    config = replace(
        oracle(seed=1, timeout_s=SHORT), recording=replace(RunConfig().recording, path=path)
    )
    return config, run_episode(config)


def test_a_short_episode_has_a_consistent_summary(recorded):
    _, result = recorded
    summary = result.to_json(include_trace=False)
    assert tuple(summary) == SUMMARY_KEYS
    json.dumps(summary)  # JSON-ready
    assert result.ended_by == "timeout" and result.safety_fault == ""
    assert result.sim_time_s == pytest.approx(SHORT)
    assert sum(result.phase_time_s.values()) == pytest.approx(SHORT)
    assert len(result.trace) == round(SHORT * 20)
    phases = [point.phase for point in result.trace]
    assert result.phase_switches == sum(a != b for a, b in zip(phases, phases[1:], strict=False))
    assert result.failed == (result.terminal_error_m > 0.05)
    assert result.converged == (result.terminal_error_m <= 0.01 and result.iou >= 0.9)
    assert 0.0 <= result.iou <= 1.0 and 0.0 <= result.terminal_flatness <= 1.0
    assert result.trace[0].time_s == 0.0
    assert result.trace[0].mean_error_m == pytest.approx(result.initial_error_m)
    assert result.initial_flatness < 0.95  # a wrinkled start
    assert result.max_force_n >= 0.0
    x, y, yaw = result.target
    assert math.isfinite(x) and math.isfinite(y) and -180.0 <= yaw < 180.0
    columns = result.to_json()["trace"]
    assert set(columns) == {"time_s", "mean_error_m", "flatness", "phase"}
    assert len(columns["time_s"]) == len(result.trace)


def test_the_same_config_gives_the_same_result_with_or_without_a_recording(recorded):
    config, result = recorded
    again = run_episode(replace(config, recording=replace(config.recording, path=None)))
    assert again == result
    assert again.trace == result.trace
    assert json.dumps(again.to_json()) == json.dumps(result.to_json())


def test_two_recordings_of_one_seed_are_distinct_and_say_what_made_them(recorded, tmp_path):
    import rerun.dataframe

    config, _ = recorded
    again = replace(config, recording=replace(config.recording, path=tmp_path / "again.rrd"))
    run_episode(again)
    first, second = (rerun.dataframe.load_recording(c.recording.path) for c in (config, again))
    assert first.recording_id() != second.recording_id()
    columns = " ".join(str(c) for c in first.schema().component_columns())
    for name in ("RecordingInfo:name", "rtff:seed", "rtff:estimator", "rtff:coarse_policy"):
        assert f"property:{name}" in columns
    assert "property:rtff:commit" in columns


def test_the_recording_is_a_non_empty_rerun_file(recorded):
    config, _ = recorded
    data = config.recording.path.read_bytes()
    assert len(data) > 10_000
    assert data[:3] == b"RRF"  # rerun's file magic


def test_random_targets_lie_inside_the_camera_view(template):
    view = RunConfig().view
    targets = [sample_target(template, seed, view, 0.02) for seed in range(20)]
    assert targets[3] == sample_target(template, 3, view, 0.02)
    assert len(set(targets)) == 20
    for pose in targets:
        xy = pose.mesh(template)[:, :2]
        assert np.all(xy >= view.lower + 0.02 - 1e-9) and np.all(xy <= view.upper - 0.02 + 1e-9)


def test_a_panel_too_large_for_the_view_is_refused(template):
    with pytest.raises(ValueError, match="does not fit into the camera view"):
        sample_target(template.scaled(3.0), 0, RunConfig().view, 0.02)


def test_a_target_off_the_table_is_refused_before_anything_runs():
    with pytest.raises(ValueError, match="outside the camera's view"):
        run_task(oracle(targets=[TargetConfig(5.0, 5.0, 0.0)]))


@pytest.mark.slow
def test_three_targets_from_a_file_are_reached_in_turn(tmp_path, capsys):
    poses = [
        {"x": 0.0, "y": 0.0, "yaw_deg": 0.0},
        {"x": 0.03, "y": 0.02, "yaw_deg": 8.0},
        {"x": -0.02, "y": 0.03, "yaw_deg": -6.0},
    ]
    targets, out = tmp_path / "line.json", tmp_path / "run.json"
    targets.write_text(json.dumps(poses))
    argv = ["run", "--targets", str(targets), "--seed", "6", "--estimator", "oracle"]
    assert main([*argv, "--timeout", "90", "--no-record", "--json", str(out)]) == 0
    assert "--- target 3 of 3" in capsys.readouterr().out
    data = json.loads(out.read_text())
    results = data["targets"]
    assert [r["target"] for r in results] == [[p["x"], p["y"], p["yaw_deg"]] for p in poses]
    for result in results:
        assert result["ended_by"] == "done" and result["converged"], result
        assert result["terminal_error_m"] <= 0.01
    # each target's episode starts where the previous one ended, off the new target
    assert results[1]["initial_error_m"] > 0.02 and results[2]["initial_error_m"] > 0.02
    assert results[1]["trace"]["time_s"][0] > results[0]["trace"]["time_s"][-1]
    assert data["config"]["task"]["targets"] == poses


def test_a_piece_of_a_garment_pattern_file_is_flattened_onto_its_target(tmp_path, capsys):
    from pattern_files import tee_pattern

    pattern, out = tee_pattern(tmp_path / "tee.dxf", astm=True), tmp_path / "run.json"
    argv = ["run", "--template", str(pattern), "--piece", "FRONT", "--size", "M"]
    assert main([*argv, "--estimator", "oracle", "--no-record", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["ended_by"] == "done" and result["converged"], result
    assert result["config"]["panel"]["piece"] == "FRONT"


def test_rtff_run_prints_a_summary_and_writes_json_with_the_config(tmp_path, capsys):
    path = tmp_path / "summary.json"
    argv = ["run", "--seed", "2", "--timeout", "0.5", "--json", str(path), "--no-record"]
    assert main([*argv, "--estimator", "oracle"]) == 0
    out = capsys.readouterr().out
    assert "terminal ‖ē_T‖" in out and "IoU" in out and "phase switches" in out
    assert "t=  0.00 s" in out  # the progress line
    summary = json.loads(path.read_text())
    assert set(SUMMARY_KEYS) <= set(summary) and summary["sim_time_s"] == pytest.approx(0.5)
    assert summary["config"]["task"]["seed"] == 2
    assert summary["config"]["estimator"]["type"] == "oracle"
    assert {"version", "commit", "dirty", "command", "python", "machine"} <= set(summary["made_by"])


def test_rtff_run_rejects_bad_flags_with_exit_status_2(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--estimator", "magic"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'magic'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--target", "0.1", "0.2"])
    assert exit_info.value.code == 2
    assert "--target" in capsys.readouterr().err
    assert main(["run", "--set", "panel.scale=-1", "--no-record"]) == 2
    assert "panel: scale must be finite and > 0" in capsys.readouterr().err
    assert main(["run", "--target", "5", "5", "0", "--no-record", "--estimator", "oracle"]) == 2
    assert "outside the camera's view" in capsys.readouterr().err


def test_auto_is_the_learned_estimator_when_the_shipped_checkpoint_exists(tmp_path):
    shipped, given = tmp_path / "shipped.safetensors", tmp_path / "given.safetensors"
    assert estimator_overrides("auto", None, shipped) == [("estimator.type", "oracle")]
    assert estimator_overrides("learned", None, shipped) == [("estimator.type", "learned")]
    assert estimator_overrides("auto", given, shipped) == [("estimator.checkpoint", str(given))]
    shipped.touch()
    assert estimator_overrides("auto", None, shipped) == []  # the config's: learned, shipped
    assert estimator_overrides("learned", given, shipped) == [
        ("estimator.type", "learned"),
        ("estimator.checkpoint", str(given)),
    ]
    assert estimator_overrides("oracle", given, shipped) == [("estimator.type", "oracle")]


def test_unavailable_components_are_refused_with_exit_status_2(capsys, tmp_path):
    learned = ["run", "--estimator", "learned", "--no-record", "--timeout", "0.1"]
    assert main([*learned, "--checkpoint", str(tmp_path / "missing.safetensors")]) == 2
    assert "missing.safetensors" in capsys.readouterr().err
    mact = ["run", "--estimator", "oracle", "--coarse", "mact", "--no-record", "--timeout", "0.1"]
    assert main([*mact, "--set", f"coarse.checkpoint={tmp_path / 'no_mact'}"]) == 2
    error = capsys.readouterr().err
    assert f"no MACT checkpoint at {tmp_path / 'no_mact'}" in error
    assert "rtff collect-demos" in error and "rtff train-mact" in error
