import json
import math
import os

import numpy as np
import pytest
import torch

from app.cli import main
from app.evaluation.harness import TrialJob, run_variants, share_the_cores
from app.evaluation.protocol import (
    DEFAULT_FIELD_OF_VIEW,
    TargetPose,
    fits_in_view,
    protocol_trials,
    read_targets,
    sample_targets,
)
from app.evaluation.report import CSV_COLUMNS, write_report
from app.evaluation.variants import Variant, paper_suite
from perception.metrics import target_mesh


def fake_trial(job: TrialJob) -> dict:
    """A deterministic stand-in episode: fails when the variant's scale is below 0.5."""
    error = 0.2 if job.variant.scale < 0.5 else 0.001 * (1 + job.trial.index % 3)
    n = 5
    return {
        "variant": job.variant.name,
        "trial": job.trial.index,
        "terminal_error_m": error,
        "iou": 0.95,
        "failed": error > 0.05,
        "converged": error <= 0.01,
        "time_to_converge_s": 10.0 + job.trial.index,
        "phase_switches": 3,
        "max_force_n": 4.5,
        "trace": {
            "time_s": list(np.linspace(0, 1, n)),
            "mean_error_m": [error] * n,
            "flatness": [1.0] * n,
            "phase": ["coarse", "coarse", "handoff", "servo", "done"],
        },
    }


def test_protocol_has_20_distinct_targets_in_view_and_the_four_orientations(template):
    targets = sample_targets(template, 20, seed=3)
    assert len(set(targets)) == 20
    x_min, x_max, y_min, y_max = DEFAULT_FIELD_OF_VIEW
    for pose in targets:
        xy = target_mesh(template, pose.x, pose.y, math.radians(pose.yaw_deg))[:, :2]
        assert x_min < xy[:, 0].min() and xy[:, 0].max() < x_max
        assert y_min < xy[:, 1].min() and xy[:, 1].max() < y_max
    yaws = np.array([p.yaw_deg for p in targets])
    assert yaws.min() < -90 and yaws.max() > 90  # any yaw
    trials = protocol_trials(targets)
    assert [t.neckline_deg for t in trials] == [0.0] * 5 + [90.0] * 5 + [180.0] * 5 + [270.0] * 5
    assert len({t.wrinkle_seed for t in trials}) == 20
    assert [t.target for t in trials] == targets
    assert sample_targets(template, 20, seed=3) == targets
    assert sample_targets(template, 20, seed=4) != targets


def test_a_pose_outside_the_view_is_rejected(template):
    assert fits_in_view(template, TargetPose(0.0, 0.0, 0.0))
    assert not fits_in_view(template, TargetPose(0.45, 0.0, 0.0))


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("not json", "not valid JSON"),
        ("[]", "non-empty JSON list"),
        ('[{"x": 0.1, "y": 0.0}]', "entry 0: field 'yaw_deg'"),
        (
            '[{"x": 0.1, "y": 0.0, "yaw_deg": 0}, {"x": "a", "y": 0, "yaw_deg": 0}]',
            "entry 1: field 'x'",
        ),
        ('[{"x": 0.1, "y": 0.0, "yaw_deg": 0, "z": 1}]', "unknown fields ['z']"),
    ],
)
def test_a_bad_targets_file_names_the_file_entry_and_field(tmp_path, content, expected):
    path = tmp_path / "targets.json"
    path.write_text(content)
    with pytest.raises(ValueError, match="targets.json") as error:
        read_targets(path)
    assert expected in str(error.value)


def test_a_targets_file_is_read(tmp_path):
    path = tmp_path / "targets.json"
    path.write_text(json.dumps([{"x": 0.1, "y": -0.05, "yaw_deg": 30}]))
    assert read_targets(path) == [TargetPose(0.1, -0.05, 30.0)]


def test_bad_fabric_or_targets_file_reports_through_the_cli(tmp_path, capsys):
    fabric = tmp_path / "fabric.yaml"
    fabric.write_text("thickness_m: -1\n")
    assert main(["evaluate", "--fabric", str(fabric), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "fabric.yaml" in err and "thickness_m" in err
    targets = tmp_path / "t.json"
    targets.write_text('[{"x": 0}]')
    assert main(["evaluate", "--targets", str(targets), "--out", str(tmp_path / "o")]) == 2
    assert "t.json" in capsys.readouterr().err


def test_the_learned_estimator_needs_a_checkpoint():
    with pytest.raises(ValueError, match="--checkpoint"):
        Variant(estimator="learned")
    assert Variant(estimator="learned", checkpoint="models/gat_default.safetensors").checkpoint


def test_paper_suite_rows():
    names = [v.name for v in paper_suite(Variant())]
    assert names[:2] == ["Full", "w/o VS"] and names[-1] == "80 % scale"
    assert len([n for n in names if n.startswith("Type")]) == 5


def test_a_variant_stops_after_its_first_five_trials_all_fail(template):
    trials = protocol_trials(sample_targets(template, 8, seed=0))
    runs = run_variants(
        [Variant(name="bad", scale=0.4), Variant(name="good")],
        trials,
        seed=0,
        show_progress=False,
        trial_runner=fake_trial,
    )
    assert runs[0].stopped_early and len(runs[0].trials) == 5
    assert not runs[1].stopped_early and len(runs[1].trials) == 8


def test_results_do_not_depend_on_the_number_of_workers(template):
    trials = protocol_trials(sample_targets(template, 6, seed=0))
    variants = [Variant(name="a"), Variant(name="b", scale=0.8)]
    one = run_variants(variants, trials, 0, workers=1, show_progress=False, trial_runner=fake_trial)
    two = run_variants(variants, trials, 0, workers=2, show_progress=False, trial_runner=fake_trial)
    assert [r.trials for r in one] == [r.trials for r in two]


def test_report_files_have_the_right_columns(tmp_path, template):
    trials = protocol_trials(sample_targets(template, 6, seed=0))
    runs = run_variants(
        [Variant(name="Full"), Variant(name="w/o VS", visual_servo=False, scale=0.4)],
        trials,
        0,
        show_progress=False,
        trial_runner=fake_trial,
    )
    write_report(tmp_path, runs, "test")
    header = (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == CSV_COLUMNS
    summary = json.loads((tmp_path / "results.json").read_text())
    assert set(summary) == {"Full", "w/o VS"}
    for row in summary.values():
        assert {"mean_error_m", "std_error_m", "mean_iou", "std_iou", "failures", "trials"} <= set(
            row
        )
    assert summary["Full"]["failures"] == 0 and summary["w/o VS"]["failures"] == 5
    assert summary["Full"]["mean_error_m"] == pytest.approx(np.mean([0.001, 0.002, 0.003] * 2))
    table = (tmp_path / "results.md").read_text()
    assert "| Full |" in table and "stopped after 5 failures" in table
    assert (tmp_path / "plots" / "variants.png").stat().st_size > 0
    assert (tmp_path / "plots" / "full_trial05.png").stat().st_size > 0


@pytest.mark.slow
def test_real_episodes_are_bit_identical_with_one_or_two_workers(template):
    trials = protocol_trials(sample_targets(template, 2, seed=1))
    kwargs = dict(show_progress=False, timeout_s=1.5)
    one = run_variants([Variant()], trials, 1, workers=1, **kwargs)
    two = run_variants([Variant()], trials, 1, workers=2, **kwargs)
    assert one[0].trials == two[0].trials
    assert [t["trial"] for t in one[0].trials] == [0, 1]
    assert one[0].trials[0]["sim_time_s"] == pytest.approx(1.5)


def test_workers_share_the_cores_between_their_torch_threads():
    threads = torch.get_num_threads()
    try:
        share_the_cores(2)
        assert torch.get_num_threads() == max(1, (os.cpu_count() or 1) // 2)
        share_the_cores(1000)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(threads)
