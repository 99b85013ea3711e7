import csv
import json
import os
from dataclasses import dataclass, replace

import numpy as np
import pytest
import torch
from PIL import Image

from app.cli import main
from app.config import RunConfig
from app.evaluation.harness import TrialJob, VariantRun, run_variants, share_the_cores
from app.evaluation.report import (
    CSV_COLUMNS,
    clear_report,
    config_sha256,
    write_report,
    write_trial,
)
from app.evaluation.variants import Variant, describe, mact_suite, paper_suite
from app.task import TargetPose, fits_in_view, protocol_trials, read_targets, sample_targets
from control.policies.base import CoarsePolicyConfig
from perception.estimator import OracleConfig

VIEW = RunConfig().view
ORACLE = RunConfig(estimator=OracleConfig())


def variant(name: str, scale: float = 1.0, visual_servo: bool = True) -> Variant:
    config = replace(
        ORACLE,
        panel=replace(ORACLE.panel, scale=scale),
        tree=replace(ORACLE.tree, visual_servo=visual_servo),
    )
    return Variant(name, config)


def targets_of(template, count: int, seed: int) -> list[TargetPose]:
    return sample_targets(template, count, seed, VIEW, 0.02)


def fake_trial(job: TrialJob) -> dict:
    """A deterministic stand-in episode: fails when the variant's scale is below 0.5.

    Its times and forces carry float noise (0.1 * 237 = 23.700000000000003), as real ones do.
    """
    error = 0.2 if job.variant.config.panel.scale < 0.5 else 0.001 * (1 + job.trial.index % 3)
    n = 5
    return {
        "variant": job.variant.name,
        "trial": job.trial.index,
        "neckline_deg": job.trial.neckline_deg,
        "wrinkle_seed": job.trial.wrinkle_seed,
        "seed": job.config().task.seed,
        "terminal_error_m": error,
        "iou": 0.95,
        "failed": error > 0.05,
        "converged": error <= 0.01,
        "time_to_converge_s": 0.1 * (237 + job.trial.index),
        "phase_switches": 3,
        "max_force_n": 4.5 + 1e-13,
        "ended_by": "done",
        "initial_error_m": 0.15,
        "initial_flatness": 0.8,
        "target": [job.trial.target.x, job.trial.target.y, job.trial.target.yaw_deg],
        "trace": {
            "time_s": list(np.linspace(0, 1, n)),
            "mean_error_m": [error] * n,
            "flatness": [1.0] * n,
            "phase": ["coarse", "coarse", "handoff", "servo", "done"],
        },
    }


def test_protocol_has_20_distinct_targets_in_view_and_the_four_orientations(template):
    targets = targets_of(template, 20, seed=3)
    assert len(set(targets)) == 20
    for pose in targets:
        xy = pose.mesh(template)[:, :2]
        assert VIEW.x_min < xy[:, 0].min() and xy[:, 0].max() < VIEW.x_max
        assert VIEW.y_min < xy[:, 1].min() and xy[:, 1].max() < VIEW.y_max
    yaws = np.array([p.yaw_deg for p in targets])
    assert yaws.min() < -90 and yaws.max() > 90  # any yaw
    trials = protocol_trials(targets)
    assert [t.neckline_deg for t in trials] == [0.0] * 5 + [90.0] * 5 + [180.0] * 5 + [270.0] * 5
    assert len({t.wrinkle_seed for t in trials}) == 20
    assert [t.target for t in trials] == targets
    assert targets_of(template, 20, seed=3) == targets
    assert targets_of(template, 20, seed=4) != targets


def test_a_pose_outside_the_view_is_rejected(template):
    assert fits_in_view(template, TargetPose(0.0, 0.0, 0.0), VIEW, 0.02)
    assert not fits_in_view(template, TargetPose(0.45, 0.0, 0.0), VIEW, 0.02)


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("not json", "not valid JSON"),
        ("[]", "non-empty JSON list"),
        ('[{"x": 0.1, "y": 0.0}]', "entry 0: yaw_deg must be a number"),
        (
            '[{"x": 0.1, "y": 0.0, "yaw_deg": 0}, {"x": "a", "y": 0, "yaw_deg": 0}]',
            "entry 1: x must be a number",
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


def test_targets_off_the_view_are_refused_through_the_cli(tmp_path, capsys):
    targets = tmp_path / "t.json"
    targets.write_text('[{"x": 5, "y": 5, "yaw_deg": 0}]')
    assert main(["evaluate", "--targets", str(targets), "--out", str(tmp_path / "o")]) == 2
    assert "outside the camera's view" in capsys.readouterr().err


def test_paper_suite_rows_say_what_they_are():
    rows = paper_suite(ORACLE)
    names = [v.name for v in rows]
    assert names[:2] == ["Full (oracle estimator)", "w/o VS (oracle estimator)"]
    assert names[-1] == "80 % scale (oracle estimator)"
    assert names[2] == "Type 1: cotton_light (oracle estimator)"
    assert len([n for n in names if n.startswith("Type")]) == 5
    assert not rows[1].config.tree.visual_servo and rows[-1].config.panel.scale == 0.8
    fabrics = {n.split(": ")[1].split(" (")[0] for n in names[2:7]}
    assert {v.config.cell.fabric for v in rows[2:7]} == fabrics
    assert paper_suite(RunConfig())[0].name == "Full (learned estimator)"


def test_mact_suite_puts_the_expert_beside_mact_and_its_ablations(tmp_path):
    from control.policies.expert import ExpertConfig
    from control.policies.mact.coarse import SHIPPED_MACT_CHECKPOINT, MACTCoarseConfig

    rows = mact_suite(RunConfig())
    assert [v.name for v in rows] == [
        "Full (learned estimator)",
        "Full (learned estimator, mact coarse policy)",
        "w/o VS (learned estimator, mact coarse policy)",
    ]
    assert isinstance(rows[0].config.coarse, ExpertConfig)
    assert rows[1].config.coarse.checkpoint == SHIPPED_MACT_CHECKPOINT
    assert rows[1].config.tree.visual_servo and not rows[2].config.tree.visual_servo
    mine = replace(RunConfig(), coarse=MACTCoarseConfig(checkpoint=tmp_path / "full"))
    rows = mact_suite(mine, tmp_path / "ii", tmp_path / "iii")
    assert [v.config.coarse.checkpoint for v in rows[1:]] == [
        tmp_path / "full",
        tmp_path / "full",
        tmp_path / "ii",
        tmp_path / "iii",
    ]
    assert rows[3].name == "(ii) w/o V̂ and E_t (learned estimator, mact coarse policy)"
    assert rows[4].name == "(iii) with D^SEG (learned estimator, mact coarse policy)"


@dataclass(frozen=True)
class FakeCoarseConfig(CoarsePolicyConfig):
    """A coarse policy other than the expert, only for its name."""


def test_a_variant_label_names_estimator_coarse_policy_and_what_differs(monkeypatch):
    # registered for this test only, so other tests see the real choices
    monkeypatch.setitem(CoarsePolicyConfig._choice_registry, "fake-coarse", FakeCoarseConfig)
    assert describe(ORACLE) == "Full (oracle estimator)"
    assert describe(RunConfig()) == "Full (learned estimator)"
    no_vs = replace(RunConfig(), tree=replace(ORACLE.tree, visual_servo=False))
    assert describe(no_vs) == "w/o VS (learned estimator)"
    changed = replace(
        ORACLE,
        coarse=FakeCoarseConfig(),
        cell=replace(ORACLE.cell, fabric="cotton_heavy"),
        panel=replace(ORACLE.panel, scale=0.8),
    )
    assert describe(changed) == (
        "Full (oracle estimator, fake-coarse coarse policy, fabric cotton_heavy, 80 % scale)"
    )
    assert paper_suite(changed)[3].name == (
        "Type 2: polyester_thin (oracle estimator, fake-coarse coarse policy)"
    )


def test_a_trial_sets_the_seed_target_start_and_the_coarse_only_time(template):
    trial = protocol_trials(targets_of(template, 7, seed=0))[6]
    full = TrialJob(variant("Full"), trial, seed=2).config()
    assert full.task.seed == 2006 and full.task.orientation_deg == 90.0
    assert (full.task.targets[0].x, full.task.targets[0].y) == (trial.target.x, trial.target.y)
    assert full.task.timeout_s == ORACLE.task.timeout_s
    no_vs = TrialJob(variant("w/o VS", visual_servo=False), trial, seed=2).config()
    assert no_vs.task.timeout_s == ORACLE.tree.coarse_only_duration_s


def test_a_variant_stops_after_its_first_five_trials_all_fail(template):
    trials = protocol_trials(targets_of(template, 8, seed=0))
    runs = run_variants(
        [variant("bad", scale=0.4), variant("good")],
        trials,
        seed=0,
        show_progress=False,
        trial_runner=fake_trial,
    )
    assert runs[0].stopped_early and len(runs[0].trials) == 5
    assert not runs[1].stopped_early and len(runs[1].trials) == 8


def test_results_do_not_depend_on_the_number_of_workers(template):
    trials = protocol_trials(targets_of(template, 6, seed=0))
    variants = [variant("a"), variant("b", scale=0.8)]
    one = run_variants(variants, trials, 0, workers=1, show_progress=False, trial_runner=fake_trial)
    two = run_variants(variants, trials, 0, workers=2, show_progress=False, trial_runner=fake_trial)
    assert [r.trials for r in one] == [r.trials for r in two]


def test_report_names_variants_rounds_for_display_and_keeps_json_exact(tmp_path, template):
    trials = protocol_trials(targets_of(template, 6, seed=0))
    full = Variant(describe(ORACLE), ORACLE)
    failing = variant("w/o VS (oracle estimator)", scale=0.4, visual_servo=False)
    runs = [
        VariantRun(full, [fake_trial(TrialJob(full, t, 0)) for t in trials[:3]], False),
        VariantRun(failing, [fake_trial(TrialJob(failing, t, 0)) for t in trials[:2]], True),
    ]
    write_report(tmp_path, runs, "test")
    summary = json.loads((tmp_path / "results.json").read_text())
    assert list(summary) == ["Full (oracle estimator)", "w/o VS (oracle estimator)"]
    exact = summary["Full (oracle estimator)"]
    for row in summary.values():
        assert {"mean_error_m", "std_error_m", "mean_iou", "std_iou", "failures", "trials"} <= set(
            row
        )
        assert row["estimator"] == "oracle" and row["coarse_policy"] == "expert"
        assert {"version", "commit", "dirty", "command", "machine"} <= set(row["made_by"])
    assert exact["failures"] == 0 and summary["w/o VS (oracle estimator)"]["failures"] == 2
    assert summary["w/o VS (oracle estimator)"]["config"]["tree"]["visual_servo"] is False
    assert exact["std_error_m"] == float(np.std([0.001, 0.002, 0.003]))
    assert exact["median_time_to_converge_s"] == 0.1 * 238 == 23.8
    assert exact["max_force_n"] == 4.5 + 1e-13
    assert summary["w/o VS (oracle estimator)"]["mean_iou"] is None  # no non-failure: null

    with (tmp_path / "results.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert [r["variant"] for r in rows] == list(summary)
    assert rows[0]["mean_error_mm"] == "2.0" and rows[0]["std_error_mm"] == "0.8"
    assert rows[0]["mean_iou"] == "0.950" and rows[0]["median_time_to_converge_s"] == "23.8"
    assert rows[0]["max_force_n"] == "4.5" and rows[1]["mean_iou"] == ""
    table = (tmp_path / "results.md").read_text()
    assert "| Full (oracle estimator) | oracle | expert | 2.0 ± 0.8 | 0.950 ± 0.000 |" in table
    assert "| w/o VS (oracle estimator) (stopped after 5 failures) |" in table
    assert "Made by rtff" in table and "commit" in table
    numbers = [line for line in table.splitlines() if line.startswith("|")]
    numbers += [" ".join(list(r.values())[:-8]) for r in rows]  # before seeds, hash, provenance
    for text in numbers:
        assert "00000" not in text and "99999" not in text  # no float noise
    seeds = [t["seed"] for t in runs[0].trials]
    assert exact["seeds"] == seeds and rows[0]["seeds"] == " ".join(map(str, seeds))
    assert rows[0]["config_sha256"] == exact["config_sha256"] == config_sha256(ORACLE)
    assert exact["config_sha256"] != summary["w/o VS (oracle estimator)"]["config_sha256"]
    assert rows[0]["commit"] == (exact["made_by"]["commit"] or "")
    assert rows[0]["command"] == exact["made_by"]["command"] and rows[0]["machine"]
    assert f"SHA-256 {exact['config_sha256'][:16]}" in table
    assert f"task seeds {', '.join(map(str, seeds))}" in table
    trial = json.loads(write_trial(tmp_path, runs[0].trials[0]).read_text())
    assert trial["made_by"]["commit"] == exact["made_by"]["commit"]
    assert (tmp_path / "trials" / "full_oracle_estimator_trial00.json").is_file()
    for stem in ("variants", "full_oracle_estimator_trial02", "w_o_vs_oracle_estimator_trial01"):
        png = tmp_path / "plots" / f"{stem}.png"
        assert Image.open(png).info["dpi"] == pytest.approx((200, 200), abs=0.01)
        assert (tmp_path / "plots" / f"{stem}.pdf").read_bytes().startswith(b"%PDF")


@pytest.mark.slow
def test_real_episodes_are_bit_identical_with_one_or_two_workers(template):
    trials = protocol_trials(targets_of(template, 2, seed=1))
    short = Variant("Full", replace(ORACLE, task=replace(ORACLE.task, timeout_s=1.5)))
    one = run_variants([short], trials, 1, workers=1, show_progress=False)
    two = run_variants([short], trials, 1, workers=2, show_progress=False)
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


def test_an_earlier_report_is_refused_or_replaced_and_other_files_stay(tmp_path):
    (tmp_path / "trials").mkdir()
    (tmp_path / "trials" / "full_trial00.json").write_text("{}")
    (tmp_path / "results.md").write_text("old")
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(
        ValueError, match=r"earlier report \(results.md, trials\); pass --overwrite"
    ):
        clear_report(tmp_path)
    clear_report(tmp_path, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    clear_report(tmp_path)  # nothing of a report left: nothing to refuse
