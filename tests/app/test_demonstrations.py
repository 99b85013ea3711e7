import json
from dataclasses import replace

import numpy as np
import pytest
import torch

import app.demonstrations as demonstrations
from app.cli import main
from app.config_files import load_config
from app.demo_perturbations import RewrinkleConfig, Rewrinkler
from app.demonstrations import (
    CONFIG_FILE,
    EPISODES_FILE,
    DemoCollectionConfig,
    collect_demos,
    plan_episode,
)
from app.task import fits_in_view
from control.impedance import ImpedanceController
from control.policies.expert import ExpertConfig, GraspDisplacementConfig, ScriptedExpert
from control.policies.mact.features import ACTION, DEPTH, MESH, SEGMENTED_DEPTH, STATE
from control.policies.pad_script import PadMotionConfig, PadScript, straight_pull
from hardware.sim.world import SimWorld
from perception.metrics import flatness, place_mesh

# The tests' small collection: the oracle estimator, a 160 x 120 camera, 2.5 s episodes.
SMALL = [
    "--estimator",
    "oracle",
    "--timeout",
    "2.5",
    "--set",
    "run.cell.camera.width=160",
    "--set",
    "run.cell.camera.height=120",
    "--no-progress",
]
REPO = "local/rtff_demos"
KEYS = (DEPTH, SEGMENTED_DEPTH, STATE, MESH, "observation.target_error", ACTION)


def small_config(**changes) -> DemoCollectionConfig:
    run = load_config(overrides=[("estimator.type", "oracle")])
    camera = replace(run.cell.camera, width=160, height=120)
    run = replace(run, cell=replace(run.cell, camera=camera))
    return DemoCollectionConfig(run=run, timeout_s=2.5, **changes)


def frames(root) -> dict[str, np.ndarray]:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    data = LeRobotDataset(REPO, root=root).hf_dataset.with_format("numpy")[:]
    return {key: np.asarray(data[key]) for key in (*KEYS, "episode_index", "frame_index")}


def assert_same_frames(a, b) -> None:
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "demos"
    assert main(["collect-demos", "--episodes", "2", "--out", str(out), *SMALL]) == 0
    return out


def test_collect_demos_writes_a_dataset_that_lerobot_loads_and_batches(collected):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    chunk = [i / 20 for i in range(5)]
    dataset = LeRobotDataset(REPO, root=collected, delta_timestamps={ACTION: chunk})
    lines = [json.loads(line) for line in (collected / EPISODES_FILE).read_text().splitlines()]
    assert dataset.num_episodes == 2 and dataset.fps == 20
    assert len(dataset) == sum(line["frames"] for line in lines) == 100  # 2.5 s at 20 Hz each
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=4)))
    assert batch[DEPTH].shape == (4, 1, 24, 32) and batch[SEGMENTED_DEPTH].shape == (4, 1, 24, 32)
    assert batch[STATE].shape == (4, 24) and batch[MESH].shape == (4, 562, 3)
    assert batch["observation.target_error"].shape == (4, 562, 6)
    assert batch[ACTION].shape == (4, 5, 8)
    assert batch[DEPTH].dtype == torch.float32 and 0.5 < batch[DEPTH].max() < 2.0  # metres
    assert not (collected / ".staging").exists()
    assert json.loads((collected / CONFIG_FILE).read_text())["run"]["estimator"]["type"] == "oracle"


def test_each_episode_says_what_made_it_and_how_it_ended(collected):
    lines = [json.loads(line) for line in (collected / EPISODES_FILE).read_text().splitlines()]
    assert [line["episode_index"] for line in lines] == [0, 1]
    for line in lines:
        assert line["estimator"] == "oracle" and line["material"] == "default"
        assert line["demonstrator"] == "expert"
        assert set(line["start"]) == {"x", "y", "neckline_deg"}
        assert set(line["target"]) == {"x", "y", "yaw_deg"}
        assert line["ended_by"] in ("handoff", "timeout")
        assert line["success"] == (line["ended_by"] == "handoff")
        assert line["ticks_without_frame"] == 0
        assert set(line["perturbations"]) == {
            "rewrinkles_planned",
            "rewrinkles",
            "grasp_displacements",
        }
    assert lines[0]["seed"] != lines[1]["seed"]


def test_the_dataset_does_not_depend_on_the_number_of_workers(collected, tmp_path):
    out = tmp_path / "two"
    assert (
        main(["collect-demos", "--episodes", "2", "--workers", "2", "--out", str(out), *SMALL]) == 0
    )
    assert_same_frames(frames(out), frames(collected))
    assert (out / EPISODES_FILE).read_text() == (collected / EPISODES_FILE).read_text()


def test_a_resumed_collection_equals_one_run(collected, tmp_path, monkeypatch):
    out = tmp_path / "resumed"
    assert collect_demos(out, small_config(episodes=1), progress=False).episodes == 1

    def interrupted(*args):
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:  # episode 1 is staged, then the write is interrupted
        patch.setattr(demonstrations, "write_dataset", interrupted)
        with pytest.raises(KeyboardInterrupt):
            collect_demos(out, small_config(episodes=2), progress=False)
    assert (out / ".staging" / "episode-000001.npz").is_file()

    def never(*args):
        raise AssertionError("a staged episode was recorded again")

    monkeypatch.setattr(demonstrations, "record_episode", never)
    summary = collect_demos(out, small_config(episodes=2), progress=False)
    assert (summary.episodes, summary.recorded) == (2, 0)
    assert_same_frames(frames(out), frames(collected))
    assert (out / EPISODES_FILE).read_text() == (collected / EPISODES_FILE).read_text()


def test_a_resume_with_other_settings_is_refused_in_one_line(collected, capsys):
    argv = ["collect-demos", "--episodes", "3", "--out", str(collected), *SMALL]
    assert main([*argv, "--seed", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "collected with seed=0, not 1" in err


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--episodes", "0"], "argument --episodes: must be an integer >= 1, got 0"),
        (["--set", "depth.factor=7"], "depth.factor: depth factor 7 must divide"),
        (["--materials", "velvet"], "--materials (materials): unknown material 'velvet'"),
        (["--set", "run.coarse.grasp_displacement.probability=2"], "probability must lie in"),
        (["--set", "perturbations.rewrinkle.max_count=-1"], "max_count must be an integer >= 0"),
        (["--set", "repo_id=nope"], "repo_id must be OWNER/NAME"),
    ],
)
def test_bad_settings_are_refused_in_one_line(flags, message, tmp_path, capsys):
    try:
        status = main(["collect-demos", "--out", str(tmp_path / "x"), *SMALL, *flags])
    except SystemExit as exit:  # argparse's own refusal
        status = exit.code
    assert status == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]  # argparse prints its usage first
    assert message in error
    assert not (tmp_path / "x" / ".staging").exists()


def test_episode_plans_are_seeded_and_start_in_view(template):
    config = small_config(episodes=3)
    plans = [plan_episode(config, template, i) for i in range(3)]
    assert plans == [plan_episode(config, template, i) for i in range(3)]
    assert plans[0] != plan_episode(small_config(episodes=3, seed=1), template, 0)
    assert len({p.start.yaw_deg for p in plans}) == 3 and len({p.seed for p in plans}) == 3
    view, margin = config.run.view, config.run.task.target_margin_m
    assert all(fits_in_view(template, p.start, view, margin) for p in plans)
    assert all(fits_in_view(template, p.target, view, margin) for p in plans)
    mixed = small_config(materials=("cotton_light", "cotton_heavy"))
    drawn = {plan_episode(mixed, template, i).material for i in range(8)}
    assert drawn == {"cotton_light", "cotton_heavy"}


def test_a_flattened_region_is_rewrinkled_while_the_world_runs(template):
    world = SimWorld(
        load_config().cell.world_config(20.0, 0), template, (ImpedanceController(),) * 2
    )
    world.reset(place_mesh(template.vertices, 0.0, 0.0, 0.0))
    config = RewrinkleConfig(probability=1.0, max_count=1, earliest_s=0.0, duration_s=(0.5, 0.5))
    rewrinkler = Rewrinkler(config, world, np.random.default_rng(0))
    assert rewrinkler.planned == 1 and rewrinkler.busy
    before = flatness(world.truth.vertices())
    for _ in range(30):
        rewrinkler.tick(world.time)
        world.step()
    (applied,) = rewrinkler.applied
    assert not rewrinkler.busy and applied["time_s"] == 0.0 and applied["duration_s"] == 0.5
    assert config.gap_m[0] <= applied["gap_m"] <= config.gap_m[1]
    assert flatness(world.truth.vertices()) < before - 0.02  # the panel buckled between them
    assert len(world.truth.physics.pinned) == 0  # and the patches were let go
    none = Rewrinkler(replace(config, probability=0.0), world, np.random.default_rng(0))
    assert none.planned == 0 and not none.busy


def test_an_operator_rewrinkles_on_request_whatever_the_schedule(template):
    world = SimWorld(
        load_config().cell.world_config(20.0, 0), template, (ImpedanceController(),) * 2
    )
    world.reset(place_mesh(template.vertices, 0.0, 0.0, 0.0))
    unscheduled = RewrinkleConfig(probability=0.0, earliest_s=100.0, duration_s=(0.5, 0.5))
    rewrinkler = Rewrinkler(unscheduled, world, np.random.default_rng(0))
    rewrinkler.request()
    assert rewrinkler.busy
    rewrinkler.tick(world.time)
    (applied,) = rewrinkler.applied
    assert applied["trigger"] == "operator" and rewrinkler.declined == 0
    nowhere = Rewrinkler(
        replace(unscheduled, pad_clearance_m=5.0), world, np.random.default_rng(0)
    )  # no region is clear of the pads
    nowhere.request()
    nowhere.tick(world.time)
    assert nowhere.applied == [] and nowhere.declined == 1 and not nowhere.busy


def test_a_displaced_script_lands_and_drags_off_the_planned_points():
    grasps = np.array([[0.0, 0.0], [0.2, 0.0]])
    script = PadScript(
        grasps, straight_pull(grasps, [[-0.05, 0], [0.05, 0]]), 1.0, PadMotionConfig(), "p"
    )
    moved = script.displaced([[0.01, 0.0], [0.0, -0.02]])
    np.testing.assert_allclose(moved.grasps, [[0.01, 0.0], [0.2, -0.02]])
    np.testing.assert_allclose(moved.path(1.0)[0], [[-0.04, 0.0], [0.25, -0.02]])
    np.testing.assert_allclose(script.grasps, grasps)


@pytest.mark.parametrize("probability", [0.0, 1.0])
def test_grasp_displacements_follow_their_probability_and_distance(template, probability):
    from control.policies.base import CoarseObservation
    from hardware.interfaces import ArmState, DualArmState
    from perception.estimator import FabricEstimate

    target = place_mesh(template.vertices, 0.1, 0.05, 0.3)
    mesh = place_mesh(template.vertices, 0.0, 0.0, 0.0)
    estimate = FabricEstimate.from_vertices(mesh, target, 0.0)
    arms = DualArmState(
        ArmState(np.array([-0.3, -0.3, 0.05])), ArmState(np.array([0.3, -0.3, 0.05]))
    )
    displacement = GraspDisplacementConfig(probability, (0.01, 0.02), seed=3)
    plain = ScriptedExpert(template, ExpertConfig())
    displaced = ScriptedExpert(template, ExpertConfig(grasp_displacement=displacement))
    observation = CoarseObservation(target, estimate, None, arms, 0.0)
    plain.act(observation)
    displaced.act(observation)
    offsets = displaced.script.grasps - plain.script.grasps
    if probability == 0.0:
        assert displaced.displacements == [] and not offsets.any()
        return
    (record,) = displaced.displacements
    side = ("left", "right").index(record.arm)
    assert 0.01 <= np.linalg.norm(offsets[side]) <= 0.02 and not offsets[1 - side].any()
    np.testing.assert_allclose(offsets[side], record.offset)
    assert record.primitive == plain.script.label


@pytest.mark.slow
def test_the_learned_estimator_is_what_the_frames_see_by_default():
    run = load_config()
    camera = replace(run.cell.camera, width=160, height=120)
    config = DemoCollectionConfig(run=replace(run, cell=replace(run.cell, camera=camera)))
    episode = demonstrations.record_episode(replace(config, timeout_s=1.0), 0)
    assert episode.metadata["estimator"] == "learned" and episode.length == 20
    assert np.isfinite(episode.frames[MESH]).all()
    oracle = demonstrations.record_episode(replace(small_config(), timeout_s=1.0), 0)
    assert oracle.metadata["start"] == episode.metadata["start"]  # the same episode
    assert np.abs(episode.frames[MESH] - oracle.frames[MESH]).max() > 1e-3  # seen differently


def test_a_teleoperated_episode_is_recorded_in_the_same_format_with_its_perturbation(
    collected, tmp_path
):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    script = tmp_path / "demo.keys"
    # deadman on, the left pad to +y, the right pad presses, a re-wrinkle, then success
    script.write_text("0 tab\n0.2 w 1.0\n0.2 m\n0.5 r\n1.5 enter\n")
    out = tmp_path / "teleop"
    argv = ["collect-demos", "--teleop", "keyboard", "--keys", str(script), "--episodes", "1"]
    assert main([*argv, "--out", str(out), *SMALL, "--timeout", "20"]) == 0
    (line,) = [json.loads(text) for text in (out / EPISODES_FILE).read_text().splitlines()]
    assert line["demonstrator"] == "teleop-keyboard"
    assert line["ended_by"] == "operator: success" and line["success"]
    assert line["frames"] > 10 and line["timing"]["periods"] > line["frames"] // 2
    (rewrinkle,) = line["perturbations"]["rewrinkles"]
    assert rewrinkle["trigger"] == "operator" and rewrinkle["time_s"] > 0
    assert line["perturbations"]["grasp_displacements"] == []
    dataset = LeRobotDataset(REPO, root=out, delta_timestamps={ACTION: [i / 20 for i in range(5)]})
    expert = LeRobotDataset(REPO, root=collected)
    assert dataset.meta.features == expert.meta.features and dataset.fps == 20
    assert dataset.num_episodes == 1 and len(dataset) == line["frames"]
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=4)))
    assert batch[DEPTH].shape == (4, 1, 24, 32) and batch[ACTION].shape == (4, 5, 8)
    actions = np.asarray(dataset.hf_dataset.with_format("numpy")[:][ACTION])
    assert actions[:, 1].max() > 0.0  # the left pad's v_y the operator asked for
    assert actions[-1, 7] == pytest.approx(4.0)  # the right pad's press, 4 N
    stored = json.loads((out / CONFIG_FILE).read_text())
    assert stored["teleop"]["device"]["type"] == "keyboard"


def test_esc_drops_the_episode_in_progress_and_ends_the_collection(tmp_path):
    script = tmp_path / "quit.keys"
    script.write_text("0 tab\n0.3 esc\n")
    out = tmp_path / "quit"
    argv = ["collect-demos", "--teleop", "keyboard", "--keys", str(script), "--episodes", "2"]
    assert main([*argv, "--out", str(out), *SMALL, "--timeout", "20"]) == 0
    assert demonstrations.dataset_episodes(out) == 0 and not (out / ".staging").exists()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--teleop", "keyboard", "--workers", "2"], "one operator demonstrates; must be 1"),
        (["--keys", "a.keys"], "--keys replays keys of the keyboard: give it with --teleop"),
        (
            ["--teleop", "keyboard", "--set", "teleop.mapping.max_linear_speed=1"],
            "max_linear_speed (1.0) must not exceed the safety filter's limit (0.1)",
        ),
    ],
)
def test_bad_teleoperated_collections_are_refused_in_one_line(flags, message, tmp_path, capsys):
    assert main(["collect-demos", "--out", str(tmp_path / "x"), *SMALL, *flags]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and message in error
