"""Tests of MeshGAT across panels: template switching, any-panel checkpoints, batching by panel."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from test_gat_training import RASTER, TINY, _sample

from perception.datasets import DatasetFormatError, DatasetWriter, raster_header, template_header
from perception.gat import (
    MeshGAT,
    TemplateMismatchError,
    load_checkpoint,
    read_checkpoint_metadata,
    save_checkpoint,
    serves_any_panel,
)
from perception.gat.evaluation import EvalConfig, evaluate_levels
from perception.gat.panels import PanelBatchSampler, concatenated, dataset_roots
from perception.gat.training import TrainConfig, train
from perception.random_outlines import random_outline
from perception.template import TemplateMesh

CONFIG = replace(TINY, image_size=32)


@pytest.fixture(scope="module")
def pocket() -> TemplateMesh:
    return TemplateMesh.from_outline(random_outline(0, "pocket"), n_vertices=80)


def _image() -> torch.Tensor:
    image = torch.zeros(1, 1, 32, 32)
    image[0, 0, 8:24, 10:22] = RASTER.floor
    return image


def test_a_model_pointed_at_another_template_predicts_as_one_built_for_it(rectangle, pocket):
    torch.manual_seed(0)
    model = MeshGAT(rectangle, CONFIG).eval()
    before = model(_image())
    built = MeshGAT(pocket, CONFIG).eval()
    built.load_state_dict(
        {
            **model.state_dict(),
            **{k: built.state_dict()[k] for k in ("rest", "boundary", "keypoints")},
        }
    )
    model.use_template(pocket)
    assert model.n_vertices == pocket.n_vertices == model(_image()).shape[1]
    assert model.template_identity["name"] == pocket.name
    assert torch.allclose(model(_image()), built(_image()))
    model.use_template(rectangle)
    assert torch.equal(model(_image()), before)


def test_a_checkpoint_of_one_panel_serves_only_it_one_of_several_serves_any(
    rectangle, pocket, tmp_path
):
    model = MeshGAT(rectangle, CONFIG)
    one = save_checkpoint(tmp_path / "one.safetensors", model)
    assert not serves_any_panel(read_checkpoint_metadata(one))
    with pytest.raises(TemplateMismatchError, match="trained for the panel 'rectangle'"):
        load_checkpoint(one, pocket)
    started, _ = load_checkpoint(one, pocket, any_template=True)
    assert started.n_vertices == pocket.n_vertices
    assert torch.equal(started.pose.bias, model.pose.bias)

    panels = [model.template_identity, MeshGAT(pocket, CONFIG).template_identity]
    several = save_checkpoint(tmp_path / "any.safetensors", model, panels=panels)
    metadata = read_checkpoint_metadata(several)
    assert serves_any_panel(metadata) and metadata["panels"] == panels
    served, _ = load_checkpoint(several, pocket)
    assert served.template_identity == panels[1]
    other = TemplateMesh.from_outline(random_outline(5, "sleeve"), n_vertices=70)
    assert load_checkpoint(several, other)[0].n_vertices == 70


def test_panel_batches_hold_one_panel_each_and_cover_every_full_batch():
    sampler = PanelBatchSampler([10, 7], batch_size=3, generator=torch.Generator().manual_seed(1))
    batches = list(sampler)
    assert len(batches) == len(sampler) == 3 + 2
    for batch in batches:
        assert len(batch) == 3 and len({index >= 10 for index in batch}) == 1
    assert len({i for b in batches for i in b}) == 15
    again = PanelBatchSampler([10, 7], batch_size=3, generator=torch.Generator().manual_seed(1))
    assert list(again) == batches


def _write_dataset(root, template, count=20, seed=0, store_template=True):
    header = {
        "template": template_header(template),
        "raster": raster_header(RASTER),
        "camera": {},
        "material_fields": ["thickness_m"],
        "manipulations": ["drop"],
        "generator": {"seed": seed},
    }
    stored = template if store_template else None
    writer = DatasetWriter(root, header, count=count, shard_size=10, template=stored)
    rng = np.random.default_rng(seed)
    for shard in range(writer.n_shards):
        writer.write(shard, [_sample(template, i, rng) for i in writer.shard_range(shard)])
    writer.finish()
    return root


@pytest.fixture(scope="module")
def panels(rectangle, pocket, tmp_path_factory):
    root = tmp_path_factory.mktemp("panels")
    _write_dataset(root / "rectangle", rectangle, seed=1)
    _write_dataset(root / "pocket", pocket, seed=2)
    return root


def test_dataset_roots_finds_a_dataset_or_a_folder_of_them(panels, tmp_path):
    assert dataset_roots(panels / "pocket") == [panels / "pocket"]
    assert dataset_roots(panels) == [panels / "pocket", panels / "rectangle"]
    with pytest.raises(DatasetFormatError, match="neither a dataset"):
        dataset_roots(tmp_path)
    items = concatenated([[{"a": torch.tensor(1)}], [{"a": torch.tensor(2)}]])
    assert [int(items[i]["panel"]) for i in range(2)] == [0, 1]


def test_training_across_panels_gives_a_checkpoint_that_serves_any_panel(
    panels, rectangle, pocket, tmp_path
):
    config = TrainConfig(
        data=panels,
        out=tmp_path / "any",
        epochs=1,
        batch_size=4,
        threads=1,
        model=TINY,
        progress=False,
        chamfer_points=64,
    )
    state = train(config, command="rtff train-gat (test)")
    assert np.isfinite(state["best_mve_m"])
    metadata = read_checkpoint_metadata(tmp_path / "any" / "best.safetensors")
    assert serves_any_panel(metadata)
    assert {p["name"] for p in metadata["panels"]} == {"rectangle", pocket.name}
    card = (tmp_path / "any" / "model_card.md").read_text()
    assert "2 panels, 40 samples" in card and "serves any panel: trained on 2 panels" in card
    unseen = TemplateMesh.from_outline(random_outline(3, "skirt"), n_vertices=90)
    model, _ = load_checkpoint(tmp_path / "any" / "best.safetensors", unseen)
    assert model(_image()).shape == (1, 90, 3)

    unseen_data = _write_dataset(tmp_path / "skirt", unseen, count=10, seed=4)
    evaluation = EvalConfig(
        data=unseen_data,
        checkpoint=tmp_path / "any" / "best.safetensors",
        out=tmp_path / "eval",
        split="all",
        levels=(0.0,),
        threads=1,
    )
    (result,) = evaluate_levels(evaluation)
    assert result.samples == 10 and np.isfinite(result.mve)
    with pytest.raises(ValueError, match="split must be test or all"):
        replace(evaluation, split="val")

    with pytest.raises(ValueError, match="leave out --accelerate"):
        train(replace(config, accelerate=True))
    with pytest.raises(ValueError, match="each brings its template"):
        train(config, rectangle)

    tuned = replace(
        config,
        data=panels / "pocket",
        out=tmp_path / "pocket",
        init=tmp_path / "any" / "last.safetensors",
    )
    train(tuned, command="fine-tune")
    metadata = read_checkpoint_metadata(tmp_path / "pocket" / "best.safetensors")
    assert not serves_any_panel(metadata) and metadata["template"]["name"] == pocket.name
    card = (tmp_path / "pocket" / "model_card.md").read_text()
    assert f"initial weights: `{tmp_path / 'any' / 'last.safetensors'}`" in card
    history = json.loads((tmp_path / "pocket" / "history.json").read_text())
    assert len(history) == 1


def test_init_and_resume_together_are_refused(panels, tmp_path):
    with pytest.raises(ValueError, match="give one of them"):
        TrainConfig(data=panels, out=tmp_path, init=tmp_path / "x", resume=True)


def test_a_dataset_without_a_stored_template_is_of_the_shipped_panel(
    panels, pocket, rectangle, tmp_path
):
    from perception.datasets import dataset_template

    assert dataset_template(panels / "pocket").name == pocket.name
    older = _write_dataset(tmp_path / "older", rectangle, count=10, store_template=False)
    shipped = dataset_template(older)
    assert shipped.name == "tshirt_front_panel" and shipped.n_vertices == rectangle.n_vertices


def test_the_orientation_scorer_sees_the_template_and_a_v6_checkpoint_loads_blind_to_it(template):
    from app.config import SHIPPED_CHECKPOINT

    assert read_checkpoint_metadata(SHIPPED_CHECKPOINT)["version"] == 6
    model, _ = load_checkpoint(SHIPPED_CHECKPOINT, template)
    weight = model.orientation.features[1].weight
    assert weight.shape[1] == 2 and not weight[:, 1].any()  # v6: the image channel alone
    image = torch.zeros(1, 1, 128, 128)
    image[0, 0, 30:100, 40:90] = 0.003
    yaws = torch.tensor([[0.0, 1.0, 3.0]])
    blind = model.upright_logits(image, yaws)
    model.use_template(TemplateMesh.from_outline(random_outline(2, "skirt")))
    assert torch.equal(model.upright_logits(image, yaws), blind)
    with torch.no_grad():
        weight[:, 1] = 0.1
    assert not torch.equal(model.upright_logits(image, yaws), blind)
