"""MACT as a LeRobot policy: network shapes, ensembling, token layouts, checkpoints, processors
and LeRobot's own ``lerobot-train`` on a tiny demonstration dataset."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.processor import PolicyProcessorPipeline
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action

from control.policies.mact.configuration_mact import MACTConfig, MACTPaperConfig
from control.policies.mact.features import (
    ACTION,
    DEPTH,
    MESH,
    SEGMENTED_DEPTH,
    STATE,
    TARGET_ERROR,
    dataset_features,
)
from control.policies.mact.modeling_mact import MACTPolicy, TemporalEnsembler
from control.policies.mact.network_mact import ACTION_IS_PAD, farthest_point_clusters
from control.policies.mact.processor_mact import make_mact_pre_post_processors

ROWS, COLS = 6, 10
VERTICES = ROWS * COLS
DEPTH_SHAPE = (1, 96, 128)
TINY = {
    "d_model": 32,
    "n_heads": 2,
    "dim_feedforward": 64,
    "n_encoder_layers": 1,
    "n_vae_encoder_layers": 1,
    "chunk_size": 5,
    "mesh_tokens": 8,
}
"""A small MACT that keeps these tests fast."""


def grid_template() -> np.ndarray:
    """A flat 6 x 10 vertex, 2 cm spaced synthetic template, centred at the origin."""
    x, y = np.meshgrid(np.arange(COLS) * 0.02, np.arange(ROWS) * 0.02)
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(VERTICES)], axis=1)
    return vertices - vertices.mean(axis=0)


def placed(vertices: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return vertices @ rotation.T + np.array([x, y, 0.0])


def frame(rng: np.random.Generator) -> dict[str, np.ndarray]:
    target = placed(grid_template(), *rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.3, 0.3))
    mesh = target + rng.normal(0.0, 0.01, target.shape)
    depth = (1.0 - rng.uniform(0.0, 0.05, DEPTH_SHAPE)).astype(np.float32)
    depth[0, :4] = 0.0
    return {
        DEPTH: depth,
        SEGMENTED_DEPTH: np.where(depth < 0.98, depth, 0.0).astype(np.float32),
        STATE: rng.normal(0.0, 1.0, 24).astype(np.float32),
        MESH: mesh.astype(np.float32),
        TARGET_ERROR: np.concatenate([target, target - mesh], axis=1).astype(np.float32),
    }


def make_config(**overrides) -> MACTConfig:
    features = dataset_features(VERTICES, DEPTH_SHAPE)
    inputs = {
        key: PolicyFeature(FeatureType.STATE, tuple(ft["shape"]))
        for key, ft in features.items()
        if key != ACTION
    }
    settings = {
        "device": "cpu",
        "input_features": inputs,
        "output_features": {ACTION: PolicyFeature(FeatureType.ACTION, (8,))},
        **TINY,
    }
    return MACTConfig(**{**settings, **overrides})


def make_batch(config: MACTConfig, batch: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    frames = [frame(rng) for _ in range(batch)]
    tensors = {key: torch.from_numpy(np.stack([f[key] for f in frames])) for key in frames[0]}
    tensors[ACTION] = torch.randn(
        batch, config.chunk_size, 8, generator=torch.Generator().manual_seed(seed)
    )
    pad = torch.zeros(batch, config.chunk_size, dtype=torch.bool)
    pad[0, -2:] = True
    tensors[ACTION_IS_PAD] = pad
    return tensors


@pytest.fixture()
def policy() -> MACTPolicy:
    torch.manual_seed(0)
    return MACTPolicy(make_config())


def test_forward_gives_a_finite_loss_and_gradients_reach_every_input_branch(policy):
    policy.train()
    loss, parts = policy(make_batch(policy.config))
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert set(parts) == {"l1_loss", "kld_loss"} and parts["kld_loss"] >= 0.0
    loss.backward()
    model = policy.model
    for module in (model.backbone, model.target_tokens, model.mesh_tokens, model.vae_encoder):
        grads = [p.grad for p in module.parameters() if p.requires_grad]
        assert grads and all(g is not None and torch.isfinite(g).all() for g in grads)
        assert any(g.abs().sum() > 0 for g in grads)


def test_padded_actions_do_not_change_the_loss(policy):
    policy.eval()
    batch = make_batch(policy.config)
    changed = dict(batch)
    changed[ACTION] = batch[ACTION].clone()
    changed[ACTION][0, -2:] += 100.0
    assert torch.equal(policy(batch)[0], policy(changed)[0])


def test_chunk_prediction_has_the_chunk_shape_and_ignores_the_actions(policy):
    batch = make_batch(policy.config, batch=3)
    chunk = policy.predict_action_chunk(batch)
    assert chunk.shape == (3, policy.config.chunk_size, 8)
    without_actions = {k: v for k, v in batch.items() if k not in (ACTION, ACTION_IS_PAD)}
    assert torch.equal(policy.predict_action_chunk(without_actions), chunk)


def test_temporal_ensembler_weights_the_oldest_prediction_most_and_reset_forgets():
    coeff = 0.5
    ensembler = TemporalEnsembler(coeff, chunk_size=4)
    chunks = [torch.full((1, 4, 2), float(k)) for k in range(3)]
    assert torch.equal(ensembler.update(chunks[0]), torch.zeros(1, 2))
    ensembler.update(chunks[1])
    weights = torch.exp(-coeff * torch.arange(3.0))
    expected = (weights * torch.tensor([0.0, 1.0, 2.0])).sum() / weights.sum()
    assert torch.allclose(ensembler.update(chunks[2]), torch.full((1, 2), expected.item()))
    ensembler.reset()
    assert torch.equal(ensembler.update(chunks[2]), torch.full((1, 2), 2.0))


def test_select_action_ensembles_one_forward_per_call_and_reset_clears_it(policy):
    batch = make_batch(policy.config, batch=2)
    first = policy.select_action(batch)
    assert first.shape == (2, 8)
    assert torch.equal(first, policy.predict_action_chunk(batch)[:, 0])
    other = make_batch(policy.config, batch=2, seed=1)
    second = policy.select_action(other)
    fresh = policy.predict_action_chunk(other)[:, 0]
    assert not torch.allclose(second, fresh)
    policy.reset()
    assert torch.equal(policy.select_action(other), fresh)


def test_without_ensembling_select_action_executes_n_action_steps_of_a_chunk():
    torch.manual_seed(0)
    policy = MACTPolicy(make_config(temporal_ensemble_coeff=None, n_action_steps=3))
    batch = make_batch(policy.config)
    chunk = policy.predict_action_chunk(batch)
    other = make_batch(policy.config, seed=1)
    actions = [policy.select_action(batch)] + [policy.select_action(other) for _ in range(2)]
    assert torch.equal(torch.stack(actions, dim=1), chunk[:, :3])
    assert torch.equal(policy.select_action(other), policy.predict_action_chunk(other)[:, 0])


@pytest.mark.parametrize(
    ("overrides", "tokens"),
    [
        ({}, 12 + 2 * 8 + 2),
        ({"mesh_tokens": None}, 12 + 2 * VERTICES + 2),
        ({"use_mesh_tokens": False}, 12 + 8 + 2),
        ({"use_mesh_tokens": False, "use_segmented_depth": True}, 12 + 8 + 2),
        ({"depth_size": None, "backbone_stage": 4}, 12 + 2 * 8 + 2),
        ({"depth_size": None, "backbone_stage": 3}, 48 + 2 * 8 + 2),
    ],
)
def test_token_layouts_of_the_flags(overrides, tokens):
    policy = MACTPolicy(make_config(**overrides))
    assert policy.config.encoder_tokens == tokens
    batch = make_batch(policy.config)
    policy.model.choose_clusters(batch[TARGET_ERROR][0, :, :3])
    latent = torch.zeros(2, policy.config.latent_dim)
    assert policy.model.encoder_input(batch, latent).shape == (2, tokens, policy.config.d_model)
    assert policy.predict_action_chunk(batch).shape == (2, policy.config.chunk_size, 8)


def test_ablations_need_only_their_features():
    features = make_config().input_features
    without_mesh = {k: v for k, v in features.items() if k not in (MESH, SEGMENTED_DEPTH)}
    MACTPolicy(make_config(use_mesh_tokens=False, input_features=without_mesh))
    with pytest.raises(ValueError, match="observation.mesh"):
        MACTPolicy(make_config(input_features=without_mesh))
    with pytest.raises(ValueError, match="observation.segmented_depth"):
        MACTPolicy(
            make_config(
                use_mesh_tokens=False, use_segmented_depth=True, input_features=without_mesh
            )
        )


def test_segmented_depth_is_a_second_backbone_channel():
    policy = MACTPolicy(make_config(use_mesh_tokens=False, use_segmented_depth=True))
    assert policy.model.backbone.body[0].in_channels == 2
    batch = make_batch(policy.config)
    changed = dict(batch, **{SEGMENTED_DEPTH: torch.zeros_like(batch[SEGMENTED_DEPTH])})
    assert not torch.allclose(
        policy.predict_action_chunk(batch), policy.predict_action_chunk(changed)
    )


def test_mesh_token_clusters_cover_every_vertex_and_follow_the_template_not_its_pose():
    template = torch.from_numpy(grid_template())
    clusters = farthest_point_clusters(template, 8)
    assert clusters.shape == (VERTICES,)
    assert torch.equal(torch.unique(clusters), torch.arange(8))
    moved = torch.from_numpy(placed(grid_template(), 0.3, -0.2, 1.1))
    assert torch.equal(farthest_point_clusters(moved, 8), clusters)


def test_every_vertex_error_reaches_the_pooled_tokens(policy):
    batch = make_batch(policy.config)
    chunk = policy.predict_action_chunk(batch)
    assert policy.model.cluster_sizes.sum() == VERTICES
    for vertex in (0, VERTICES // 2, VERTICES - 1):
        changed = dict(batch, **{TARGET_ERROR: batch[TARGET_ERROR].clone()})
        changed[TARGET_ERROR][:, vertex, 3:] += 0.05
        assert not torch.allclose(policy.predict_action_chunk(changed), chunk)


def test_save_and_load_give_identical_outputs_and_keep_the_clusters(policy, tmp_path):
    batch = make_batch(policy.config)
    chunk = policy.predict_action_chunk(batch)
    policy.save_pretrained(tmp_path)
    loaded = MACTPolicy.from_pretrained(tmp_path)
    assert torch.equal(loaded.model.clusters, policy.model.clusters)
    assert torch.equal(loaded.predict_action_chunk(batch), chunk)


def test_processors_normalise_state_and_action_and_leave_depth_and_meshes_raw():
    config = make_config()
    stats = {
        STATE: {"mean": torch.full((24,), 2.0), "std": torch.full((24,), 4.0)},
        ACTION: {"mean": torch.full((8,), -1.0), "std": torch.full((8,), 0.5)},
        DEPTH: {"mean": torch.full(DEPTH_SHAPE, 0.5), "std": torch.full(DEPTH_SHAPE, 0.1)},
        MESH: {"mean": torch.ones(VERTICES, 3), "std": torch.ones(VERTICES, 3)},
    }
    preprocessor, postprocessor = make_mact_pre_post_processors(config, dataset_stats=stats)
    rng = np.random.default_rng(0)
    observation = {key: torch.from_numpy(value) for key, value in frame(rng).items()}
    observation[ACTION] = torch.ones(8)
    processed = preprocessor(observation)
    assert torch.allclose(processed[STATE][0], (observation[STATE] - 2.0) / 4.0)
    assert torch.allclose(processed[ACTION][0], torch.full((8,), 4.0))
    for key in (DEPTH, MESH, TARGET_ERROR):
        assert torch.equal(processed[key][0], observation[key])
    assert torch.allclose(postprocessor(torch.zeros(1, 8)), torch.full((1, 8), -1.0))


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"d_model": 30, "n_heads": 3}, "d_model"),
        ({"backbone_stage": 2}, "backbone_stage"),
        ({"temporal_ensemble_coeff": 0.01, "n_action_steps": 2}, "n_action_steps"),
        ({"n_action_steps": 9, "temporal_ensemble_coeff": None}, "n_action_steps"),
        ({"mesh_tokens": 0}, "mesh_tokens"),
        ({"length_scale_m": 0.0}, "length_scale_m"),
        ({"depth_size": (0, 64)}, "depth_size"),
        ({"chunk_size": 0}, "chunk_size"),
    ],
)
def test_invalid_configurations_name_their_key(overrides, key):
    with pytest.raises(ValueError, match=f"policy.{key}"):
        make_config(**overrides)


def test_too_many_mesh_tokens_is_an_error():
    with pytest.raises(ValueError, match="policy.mesh_tokens"):
        MACTPolicy(make_config(mesh_tokens=VERTICES + 1))


def test_paper_configuration_keeps_every_vertex_as_a_token():
    config = MACTPaperConfig(
        device="cpu",
        input_features=make_config().input_features,
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (8,))},
    )
    config.validate_features()
    assert (config.d_model, config.chunk_size, config.mesh_tokens) == (512, 100, None)
    assert config.encoder_tokens == 3 * 4 + 2 * VERTICES + 2


def write_dataset(root: Path) -> None:
    dataset = LeRobotDataset.create(
        "local/tiny",
        fps=20,
        features=dataset_features(VERTICES, DEPTH_SHAPE),
        root=root,
        use_videos=False,
    )
    rng = np.random.default_rng(0)
    for _ in range(2):
        for _ in range(8):
            dataset.add_frame(
                {
                    **frame(rng),
                    ACTION: rng.normal(0.0, 0.1, 8).astype(np.float32),
                    "task": "flatten",
                }
            )
        dataset.save_episode()
    dataset.finalize()


def test_lerobot_train_trains_and_checkpoints_mact(tmp_path):
    train = Path(sys.executable).with_name("lerobot-train")
    if shutil.which(str(train)) is None:
        pytest.skip(f"{train} is not installed")
    write_dataset(tmp_path / "data")
    output = tmp_path / "out"
    tiny = [f"--policy.{key}={value}" for key, value in TINY.items()]
    command = [
        str(train),
        "--policy.type=mact",
        "--dataset.repo_id=local/tiny",
        f"--dataset.root={tmp_path / 'data'}",
        "--steps=3",
        "--batch_size=2",
        "--num_workers=0",
        "--save_freq=3",
        "--log_freq=1",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--wandb.enable=false",
        f"--output_dir={output}",
        *tiny,
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 0, result.stderr[-4000:]
    checkpoint = output / "checkpoints" / "000003" / "pretrained_model"
    assert (checkpoint / "model.safetensors").is_file()
    loaded = MACTPolicy.from_pretrained(checkpoint)
    assert loaded.config.d_model == TINY["d_model"]
    assert loaded.model.clusters.min() >= 0
    preprocessor = PolicyProcessorPipeline.from_pretrained(checkpoint, "policy_preprocessor.json")
    postprocessor = PolicyProcessorPipeline.from_pretrained(
        checkpoint,
        "policy_postprocessor.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    observation = {k: torch.from_numpy(v) for k, v in frame(np.random.default_rng(1)).items()}
    action = postprocessor(loaded.select_action(preprocessor(observation)))
    assert action.shape == (1, 8) and torch.isfinite(action).all()
