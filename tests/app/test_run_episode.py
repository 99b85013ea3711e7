import json
import math
import sys

import numpy as np
import pytest

from app.cli import main
from app.run_command import resolve_estimator
from app.run_episode import (
    SUMMARY_KEYS,
    EpisodeSpec,
    camera_view,
    run_episode,
    sample_target,
)
from control.controller import DualArmController
from perception.metrics import place_mesh

SHORT = 1.0  # sim seconds: the tree's first phases, not a whole episode


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("recording") / "episode.rrd"
    spec = EpisodeSpec(seed=1, timeout_s=SHORT, record=path)
    return spec, run_episode(spec)


def test_a_short_episode_has_a_consistent_summary(recorded):
    spec, result = recorded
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


def test_the_same_spec_gives_the_same_result_with_or_without_a_recording(recorded):
    spec, result = recorded
    again = run_episode(EpisodeSpec(seed=spec.seed, timeout_s=spec.timeout_s))
    assert again == result
    assert again.trace == result.trace
    assert json.dumps(again.to_json()) == json.dumps(result.to_json())


def test_the_recording_is_a_non_empty_rerun_file(recorded):
    spec, _ = recorded
    data = spec.record.read_bytes()
    assert len(data) > 10_000
    assert data[:3] == b"RRF"  # rerun's file magic


def test_random_targets_lie_inside_the_camera_view(template):
    view = camera_view(DualArmController())
    targets = [sample_target(template, seed, view) for seed in range(20)]
    assert targets[3] == sample_target(template, 3, view)
    assert len(set(targets)) == 20
    for x, y, yaw in targets:
        xy = place_mesh(template.vertices, x, y, math.radians(yaw))[:, :2]
        assert np.all(xy >= view.lower + 0.02 - 1e-9) and np.all(xy <= view.upper - 0.02 + 1e-9)


def test_a_panel_too_large_for_the_view_is_refused(template):
    with pytest.raises(ValueError, match="does not fit into the camera view"):
        sample_target(template.scaled(3.0), 0, camera_view(DualArmController()))


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("seed", -1, "seed must be >= 0"),
        ("target", (0.0, float("nan"), 0.0), "target must be three finite numbers"),
        ("fabric", "silk", "unknown material"),
        ("scale", 0.0, "scale must be finite and > 0"),
        ("estimator", "magic", "estimator must be one of"),
        ("coarse", "random", "coarse must be one of"),
        ("timeout_s", -5.0, "timeout_s must be finite and > 0"),
    ],
)
def test_the_spec_names_the_broken_constraint(field, value, message):
    with pytest.raises(ValueError, match=message):
        EpisodeSpec(**{field: value})


def test_rtff_run_prints_a_summary_and_writes_json(tmp_path, capsys):
    path = tmp_path / "summary.json"
    assert main(["run", "--seed", "2", "--timeout", "0.5", "--json", str(path), "--no-record"]) == 0
    out = capsys.readouterr().out
    assert "terminal ‖ē_T‖" in out and "IoU" in out and "phase switches" in out
    assert "t=  0.00 s" in out  # the progress line
    summary = json.loads(path.read_text())
    assert set(SUMMARY_KEYS) <= set(summary) and summary["sim_time_s"] == pytest.approx(0.5)


def test_rtff_run_rejects_bad_flags_with_exit_status_2(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--estimator", "magic"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'magic'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--target", "0.1", "0.2"])
    assert exit_info.value.code == 2
    assert "--target" in capsys.readouterr().err
    assert main(["run", "--scale", "-1", "--no-record"]) == 2
    assert "scale must be finite and > 0" in capsys.readouterr().err


def test_auto_is_the_learned_estimator_when_the_shipped_checkpoint_exists(tmp_path):
    shipped, given = tmp_path / "shipped.safetensors", tmp_path / "given.safetensors"
    assert resolve_estimator("auto", None, shipped) == ("oracle", None)
    assert resolve_estimator("learned", None, shipped) == ("learned", None)  # refused by the spec
    assert resolve_estimator("auto", given, shipped) == ("learned", given)
    shipped.touch()
    assert resolve_estimator("auto", None, shipped) == ("learned", shipped)
    assert resolve_estimator("learned", None, shipped) == ("learned", shipped)
    assert resolve_estimator("learned", given, shipped) == ("learned", given)
    assert resolve_estimator("oracle", None, shipped) == ("oracle", None)
    with pytest.raises(ValueError, match="the learned estimator needs a checkpoint"):
        EpisodeSpec(estimator="learned")


def test_unavailable_components_are_refused_with_exit_status_2(capsys, monkeypatch, tmp_path):
    learned = ["run", "--estimator", "learned", "--no-record", "--timeout", "0.1"]
    checkpoint = ["--checkpoint", str(tmp_path / "missing.safetensors")]
    monkeypatch.setitem(sys.modules, "perception.learned_estimator", None)  # import fails
    assert main(learned + checkpoint) == 2
    assert "learned estimator is not available yet" in capsys.readouterr().err
    monkeypatch.undo()
    assert main(learned + checkpoint) == 2  # the checkpoint does not exist
    assert "missing.safetensors" in capsys.readouterr().err
    assert main(["run", "--coarse", "mact", "--no-record", "--timeout", "0.1"]) == 2
    assert "MACT coarse policy is not available yet" in capsys.readouterr().err
