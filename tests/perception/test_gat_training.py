"""Tests of MeshGAT training (schedule, checkpoints, resume, card) and its evaluation."""

import json
from dataclasses import replace

import numpy as np
import pytest
import shapely
import torch
from safetensors import safe_open
from shapely import contains_xy

from perception.datasets import DatasetWriter, Sample, raster_header, template_header
from perception.gat import MeshGATConfig, load_checkpoint
from perception.gat.evaluation import EvalConfig, run_evaluation
from perception.gat.training import TrainConfig, learning_rate_at, train
from perception.metrics import place_mesh
from perception.rasterize import RasterConfig, image_to_points
from perception.refine import RefineConfig

RASTER = RasterConfig(resolution=32, extent_m=0.8)
TINY = MeshGATConfig(
    encoder_width=4, global_features=8, local_features=8, hidden=4, heads=2, layers=1
)


def _sample(template, index, rng):
    mesh = place_mesh(template.vertices, 0.0, 0.0, rng.uniform(-np.pi, np.pi))
    mesh[:, 2] = 0.02 * np.exp(-np.sum((mesh[:, :2] - rng.uniform(-0.1, 0.1, 2)) ** 2, 1) / 0.003)
    footprint = shapely.union_all(shapely.polygons(mesh[template.faces][:, :, :2]))
    centres = RASTER.pixel_centres()
    inside = contains_xy(footprint, centres[..., 0], centres[..., 1])
    depth = np.zeros(inside.shape, np.float32)
    depth[inside] = RASTER.floor
    return Sample(
        index=index,
        seed=index,
        depth=depth,
        mesh=mesh.astype(np.float32),
        points=image_to_points(depth, RASTER),
        offset=np.zeros(3),
        material=np.zeros(1),
        scale=1.0,
        manipulation="drop",
    )


@pytest.fixture(scope="module")
def dataset(rectangle, tmp_path_factory):
    root = tmp_path_factory.mktemp("gat_data")
    header = {
        "template": template_header(rectangle),
        "raster": raster_header(RASTER),
        "camera": {},
        "material_fields": ["thickness_m"],
        "manipulations": ["drop"],
        "generator": {"seed": 5},
    }
    writer = DatasetWriter(root, header, count=20, shard_size=10)
    rng = np.random.default_rng(0)
    for shard in range(writer.n_shards):
        writer.write(shard, [_sample(rectangle, i, rng) for i in writer.shard_range(shard)])
    writer.finish()
    return root


def test_learning_rate_schedules():
    config = TrainConfig(data=".", out=".", epochs=11, learning_rate=1e-3)
    assert learning_rate_at(config, 7) == 1e-3
    cosine = replace(config, lr_schedule="cosine")
    assert learning_rate_at(cosine, 0) == pytest.approx(1e-3)
    assert learning_rate_at(cosine, 10) == pytest.approx(1e-5)
    assert learning_rate_at(cosine, 5) == pytest.approx(0.505e-3)


def test_train_config_validation_names_the_broken_constraint():
    with pytest.raises(ValueError, match="epochs"):
        TrainConfig(data=".", out=".", epochs=0)
    with pytest.raises(ValueError, match="lr_schedule"):
        TrainConfig(data=".", out=".", lr_schedule="step")


def test_training_writes_checkpoints_and_a_card_and_resumes(dataset, rectangle, tmp_path):
    out = tmp_path / "run"
    config = TrainConfig(
        data=dataset,
        out=out,
        epochs=1,
        batch_size=4,
        learning_rate=1e-3,
        threads=1,
        model=TINY,
        progress=False,
        chamfer_points=64,
    )
    state = train(config, rectangle, command="rtff train-gat (test)")
    assert state["epoch"] == 1 and state["best_epoch"] == 1
    for name in ("best.safetensors", "last.safetensors", "last.optimizer.safetensors"):
        assert (out / name).is_file()
    model, card = load_checkpoint(out / "best.safetensors", rectangle)
    assert model.config.image_size == 32 and card["raster"]["resolution"] == 32
    assert np.isfinite(card["val"]["mve_m"])
    resumed = train(replace(config, epochs=2, resume=True), rectangle, command="resumed")
    assert resumed["epoch"] == 2 and resumed["commands"] == ["rtff train-gat (test)", "resumed"]
    history = json.loads((out / "history.json").read_text())
    assert [r["epoch"] for r in history] == [1, 2]
    with safe_open(str(out / "last.optimizer.safetensors"), framework="pt") as handle:
        steps = handle.get_tensor("pose.weight/step")
    assert int(steps) == 2 * (16 // 4)  # both epochs' Adam steps: the moments were restored
    text = (out / "model_card.md").read_text()
    assert "epochs run: 2 of 2" in text and "`resumed` (from epoch 2)" in text

    evaluation = EvalConfig(
        data=dataset,
        checkpoint=out / "best.safetensors",
        out=tmp_path / "eval",
        levels=(0.0, 0.3),
        threads=1,
        refine=RefineConfig(steps=5),
    )
    card_path = out / "model_card.md"
    results = run_evaluation(evaluation, card_path, rectangle)
    run_evaluation(evaluation, card_path, rectangle)
    assert [r.occlusion for r in results] == [0.0, 0.3] and results[0].samples == 2
    assert all(r.chamfer_after < r.chamfer_before for r in results)
    assert all(r.mve > 0 and r.mke > 0 and r.mve_search_only > 0 for r in results)
    for name in ("eval_perception.json", "eval_perception.md", "eval_perception.png"):
        assert (tmp_path / "eval" / name).is_file()
    assert card_path.read_text().count("## Evaluation (test split)") == 1


def test_resume_without_a_checkpoint_and_a_dataset_of_another_template_are_refused(
    dataset, template, rectangle, tmp_path
):
    from perception.gat import CheckpointError

    config = TrainConfig(data=dataset, out=tmp_path, model=TINY, progress=False, resume=True)
    with pytest.raises(CheckpointError, match="does not exist"):
        train(config, rectangle)
    with pytest.raises(ValueError, match="made for template"):
        train(replace(config, resume=False), template)


def _tensors(path):
    with safe_open(str(path), framework="pt") as handle:
        return {key: handle.get_tensor(key) for key in handle.keys()}  # noqa: SIM118


def test_under_accelerate_one_cpu_process_trains_the_same_model(dataset, rectangle, tmp_path):
    pytest.importorskip("accelerate", reason="accelerate comes with lerobot")
    config = TrainConfig(
        data=dataset,
        out=tmp_path / "plain",
        epochs=2,
        batch_size=4,
        learning_rate=1e-3,
        threads=1,
        device="cpu",
        model=TINY,
        progress=False,
        chamfer_points=64,
    )
    plain = train(config, rectangle)
    accelerated = train(replace(config, out=tmp_path / "accelerate", accelerate=True), rectangle)
    assert accelerated["best_mve_m"] == plain["best_mve_m"]
    for name in ("best.safetensors", "last.safetensors", "last.optimizer.safetensors"):
        expected, got = (
            _tensors(tmp_path / "plain" / name),
            _tensors(tmp_path / "accelerate" / name),
        )
        assert sorted(got) == sorted(expected)
        for key, tensor in expected.items():
            assert torch.equal(got[key], tensor), f"{name}: {key}"
    history = [
        json.loads((tmp_path / run / "history.json").read_text()) for run in ("plain", "accelerate")
    ]
    for record in (*history[0], *history[1]):
        record.pop("seconds")
    assert history[0] == history[1]


def test_several_launched_processes_without_accelerate_are_refused(
    dataset, rectangle, tmp_path, monkeypatch
):
    monkeypatch.setenv("WORLD_SIZE", "2")
    config = TrainConfig(data=dataset, out=tmp_path, model=TINY, progress=False)
    with pytest.raises(ValueError, match="launched on 2 processes: pass --accelerate"):
        train(config, rectangle)
