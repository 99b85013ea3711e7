"""``rtff train-mact`` on a tiny demonstration dataset; the trained MACT as the coarse policy."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from app.cli import build_parser
from app.commands.train_mact import config_of
from control.policies.base import CoarseObservation, CoarsePolicyContext
from control.policies.mact.coarse import MACTCheckpointError, MACTCoarseConfig
from control.policies.mact.configuration_mact import MACTPaperConfig
from control.policies.mact.features import ACTION, dataset_features
from control.policies.mact.training import (
    EPISODES_FILE,
    REPO_ID,
    MACTTrainConfig,
    split_episodes,
    train_mact,
)
from hardware.interfaces import (
    ArmState,
    CameraIntrinsics,
    DualArmCommand,
    DualArmState,
    RgbdFrame,
)
from perception.estimator import FabricEstimate
from perception.template import default_template

VERTICES = 40
DEPTH_SHAPE = (1, 96, 128)
TINY = {
    "d_model": 32,
    "n_heads": 2,
    "dim_feedforward": 64,
    "n_encoder_layers": 1,
    "n_vae_encoder_layers": 1,
    "chunk_size": 4,
    "mesh_tokens": 8,
}


@pytest.fixture(scope="module")
def template():
    return default_template(n_vertices=VERTICES)


@pytest.fixture(scope="module")
def demos(tmp_path_factory, template):
    """Six 12-frame episodes whose action follows the mean error; episode 2 missed the handoff."""
    root = tmp_path_factory.mktemp("demos") / "demos"
    features = dataset_features(VERTICES, DEPTH_SHAPE)
    dataset = LeRobotDataset.create(REPO_ID, fps=20, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    records = []
    for episode in range(6):
        for _ in range(12):
            offset = rng.normal(0.0, 0.02, 3) * [1.0, 1.0, 0.0]
            target = template.vertices
            mesh = target + offset
            action = np.concatenate([-offset[:2] * 5.0, [0.0, 2.0], offset[:2] * 5.0, [0.0, 1.0]])
            dataset.add_frame(
                {
                    "observation.depth": rng.uniform(0.95, 1.0, DEPTH_SHAPE).astype(np.float32),
                    "observation.segmented_depth": np.zeros(DEPTH_SHAPE, np.float32),
                    "observation.state": rng.normal(0.0, 1.0, 24).astype(np.float32),
                    "observation.mesh": mesh.astype(np.float32),
                    "observation.target_error": np.concatenate(
                        [target, mesh - target], axis=1
                    ).astype(np.float32),
                    ACTION: action.astype(np.float32),
                    "task": "flatten and align the panel",
                }
            )
        dataset.save_episode()
        records.append({"episode_index": episode, "success": episode != 2})
    dataset.finalize()
    (root / EPISODES_FILE).write_text("".join(json.dumps(r) + "\n" for r in records))
    return root


def tiny_training(demos, out, **overrides) -> MACTTrainConfig:
    from control.policies.mact.configuration_mact import MACTConfig

    settings = {
        "data": demos,
        "out": out,
        "steps": 4,
        "batch_size": 4,
        "validation_episodes": 1,
        "validate_every": 2,
        "workers": 0,
        "device": "cpu",
        "progress": False,
        "policy": MACTConfig(**TINY),
    }
    return MACTTrainConfig(**{**settings, **overrides})


def test_failed_demonstrations_are_left_out_and_the_last_ones_validate(demos):
    assert split_episodes(demos, 6, 1, include_failed=False) == ([0, 1, 3, 4], [5])
    assert split_episodes(demos, 6, 2, include_failed=True) == ([0, 1, 2, 3], [4, 5])
    with pytest.raises(ValueError, match="has 5 usable episodes"):
        split_episodes(demos, 6, 5, include_failed=False)


def test_frames_in_memory_are_the_items_lerobot_gives(demos):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    from control.policies.mact.training import DemonstrationFrames

    chunk = 5
    meta = LeRobotDatasetMetadata(REPO_ID, root=demos)
    lerobot = LeRobotDataset(
        REPO_ID, root=demos, delta_timestamps={ACTION: [i / 20 for i in range(chunk)]}
    )
    keys = [k for k in meta.features if k.startswith("observation.") or k == ACTION]
    frames = DemonstrationFrames(lerobot.hf_dataset, meta, [1, 3], keys, chunk)
    assert (frames.num_episodes, frames.num_frames) == (2, 24)
    for index, row in ((0, 12), (9, 21), (11, 23), (12, 36), (23, 47)):
        mine, theirs = frames[index], lerobot[row]
        for key in (*keys, "action_is_pad"):
            assert torch.equal(mine[key], theirs[key]), (index, key)
    assert frames[11]["action_is_pad"].tolist() == [False, True, True, True, True]


@pytest.fixture(scope="module")
def trained(demos, tmp_path_factory):
    out = tmp_path_factory.mktemp("mact") / "run"
    state = train_mact(tiny_training(demos, out), command="rtff train-mact (test)")
    return out, state


def test_training_writes_lerobot_checkpoints_history_and_a_model_card(trained):
    out, state = trained
    assert state["step"] == 4 and state["best_step"] in (2, 4)
    for part in ("best/pretrained_model", "last/pretrained_model"):
        names = {p.name for p in (out / part).iterdir()}
        assert {"config.json", "model.safetensors", "policy_preprocessor.json"} <= names
    assert (out / "last" / "training_state" / "training_step.json").is_file()
    from safetensors import safe_open

    with safe_open(str(out / "best" / "pretrained_model" / "model.safetensors"), "pt") as weights:
        dtypes = {weights.get_tensor(key).dtype for key in weights.keys()}  # noqa: SIM118
    assert torch.float16 in dtypes and torch.float32 not in dtypes
    history = json.loads((out / "history.json").read_text())
    assert [r["step"] for r in history] == [2, 4]
    assert all(np.isfinite(r["val_l1"]) and r["val_l1"] > 0 for r in history)
    card = (out / "best" / "pretrained_model" / "model_card.md").read_text()
    assert "rtff train-mact (test)" in card and "trained on 4 episodes" in card
    assert "validated on 1" in card and "missed the handoff left out" in card


def test_training_resumes_where_it_stopped(trained, demos, tmp_path):
    out, _ = trained
    copy = tmp_path / "run"
    import shutil

    shutil.copytree(out, copy)
    state = train_mact(tiny_training(demos, copy, steps=6, resume=True), command="again")
    assert state["step"] == 6 and state["starts"] == [0, 4]
    assert [r["step"] for r in json.loads((copy / "history.json").read_text())] == [2, 4, 6]


def test_resume_without_a_run_is_refused(demos, tmp_path):
    with pytest.raises(ValueError, match="cannot resume"):
        train_mact(tiny_training(demos, tmp_path / "empty", resume=True))


def observation(template, rng) -> CoarseObservation:
    intrinsics = CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0)
    frame = RgbdFrame(
        rgb=np.zeros((480, 640, 3), np.uint8),
        depth=np.full((480, 640), 0.98, np.float32),
        intrinsics=intrinsics,
        camera_to_world=np.eye(4),
    )
    target = template.vertices
    mesh = target + [0.01, -0.02, 0.0]
    arms = DualArmState(ArmState(np.array([0.1, 0.0, 0.01])), ArmState(np.array([-0.1, 0, 0.01])))
    estimate = FabricEstimate.from_vertices(mesh, target, 0.0)
    return CoarseObservation(target, estimate, frame, arms, 0.0)


def test_the_trained_policy_drives_the_coarse_phase(trained, template):
    out, _ = trained
    config = MACTCoarseConfig(checkpoint=out / "best" / "pretrained_model")
    policy = config.build(CoarsePolicyContext(template, 0.025))
    rng = np.random.default_rng(1)
    commands = [policy.act(observation(template, rng)) for _ in range(3)]
    for command in commands:
        assert isinstance(command, DualArmCommand)
        assert np.all(np.isfinite(command.as_vector()))
        assert command.left.fz >= 0.0 and command.right.fz >= 0.0
    policy.reset()
    assert policy.act(observation(template, rng)) == commands[0]


def test_a_checkpoint_of_another_panel_is_refused_in_one_line(trained):
    out, _ = trained
    config = MACTCoarseConfig(checkpoint=out / "best" / "pretrained_model")
    with pytest.raises(MACTCheckpointError, match="template of 40 vertices, the panel's has 50"):
        config.build(CoarsePolicyContext(default_template(n_vertices=50), 0.025))


def test_the_command_line_names_the_ablations_and_the_paper_layout():
    parser = build_parser()
    args = parser.parse_args(
        ["train-mact", "--data", "d", "--out", "o", "--ablation", "segmented-depth", "--chunk", "8"]
    )
    config = config_of(args)
    assert not config.policy.use_mesh_tokens and config.policy.use_segmented_depth
    assert config.policy.chunk_size == 8
    paper = config_of(parser.parse_args(["train-mact", "--data", "d", "--out", "o", "--paper"]))
    assert isinstance(paper.policy, MACTPaperConfig) and paper.policy.mesh_tokens is None


def test_a_fresh_process_loads_a_checkpoint_with_its_processor_steps(trained):
    """The coarse policy registers MACT's processor steps itself (nothing else imported them)."""
    import subprocess
    import sys

    out, _ = trained
    code = (
        "from control.policies.mact.coarse import load_mact; "
        f"policy, pre, post = load_mact({str(out / 'best' / 'pretrained_model')!r}); "
        "print(type(policy).__name__, len(pre.steps))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split()[-2:] == ["MACTPolicy", "5"]


def test_a_fresh_process_resumes_a_run(trained, demos, tmp_path):
    """``rtff train-mact --resume`` loads the last run's processors in a process of its own."""
    import shutil
    import subprocess
    import sys

    out, _ = trained
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    sizes = [f"policy.{key}={value}" for key, value in TINY.items()]
    command = [
        *("train-mact", "--data", str(demos), "--out", str(copy), "--steps", "6", "--resume"),
        *("--batch-size", "4", "--validation-episodes", "1", "--validate-every", "2"),
        *("--workers", "0", "--device", "cpu", "--no-progress"),
        *(part for size in sizes for part in ("--set", size)),
    ]
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", *command],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads((copy / "state.json").read_text())["step"] == 6
