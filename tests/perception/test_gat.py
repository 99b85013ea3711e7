"""Tests of the MeshGAT model, its attention layer and its checkpoints."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from perception.gat import (
    CheckpointError,
    GATv2Layer,
    MeshGAT,
    MeshGATConfig,
    load_checkpoint,
    message_edges,
    read_checkpoint_metadata,
    save_checkpoint,
    segment_softmax,
)

TINY = MeshGATConfig(
    image_size=32,
    encoder_width=4,
    global_features=8,
    local_features=8,
    hidden=4,
    heads=2,
    layers=1,
    iterations=2,
    yaw_hypotheses=0,
)


def _trained_looking(model: MeshGAT, seed: int = 0) -> MeshGAT:
    """Perturb every parameter so the outputs depend on the image (the decoders start at 0)."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.add_(0.1 * torch.randn(parameter.shape, generator=generator))
    return model.eval()


@pytest.mark.parametrize("fixture", ["template", "rectangle"])
def test_output_has_one_xyz_per_template_vertex_for_any_template(fixture, request):
    mesh = request.getfixturevalue(fixture)
    model = MeshGAT(mesh, TINY)
    rounds = model.forward_rounds(torch.rand(3, 1, 32, 32))
    assert len(rounds) == TINY.iterations + 1
    assert all(r.shape == (3, mesh.n_vertices, 3) for r in rounds)
    assert model.predict(np.zeros((32, 32))).shape == (mesh.n_vertices, 3)


def test_an_untrained_model_starts_at_the_template_and_outputs_depend_on_the_image(rectangle):
    model = MeshGAT(rectangle, TINY)
    images = torch.rand(2, 1, 32, 32)
    np.testing.assert_allclose(model(images)[0].detach().numpy(), rectangle.vertices, atol=1e-6)
    _trained_looking(model)
    out = model(images).detach()
    assert (out[0] - out[1]).abs().max() > 1e-4


def test_the_rigid_stage_turns_and_shifts_the_template(rectangle):
    model = MeshGAT(rectangle, TINY)
    with torch.no_grad():
        model.pose.bias.copy_(torch.tensor([0.0, 2.0, 0.1, -0.05]))  # 90 degrees, unnormalised
    rigid = model.eval().forward_rounds(torch.rand(1, 1, 32, 32))[0][0].detach().numpy()
    x, y = rectangle.vertices[:, 0], rectangle.vertices[:, 1]
    expected = np.column_stack([-y + 0.1, x - 0.05, np.zeros_like(x)])
    np.testing.assert_allclose(rigid, expected, atol=1e-6)


@pytest.mark.parametrize("yaw_deg", [0.0, 100.0, 250.0])
def test_the_yaw_search_finds_the_orientation_of_the_footprint(template, yaw_deg):
    model = MeshGAT(template, replace(TINY, image_size=64, yaw_hypotheses=72)).eval()
    yaw = np.radians(yaw_deg)
    image = model._footprint(template, yaw).astype(np.float32) * 0.2
    found = float(model.initial_yaw(torch.from_numpy(image)[None, None])[0])
    assert abs((found - yaw + np.pi) % (2 * np.pi) - np.pi) < np.radians(5.1)
    start = model.forward_rounds(torch.from_numpy(image)[None, None])[0][0].detach().numpy()
    c, s = np.cos(found), np.sin(found)
    x, y = template.vertices[:, 0], template.vertices[:, 1]
    np.testing.assert_allclose(
        start[:, :2], np.column_stack([c * x - s * y, s * x + c * y]), atol=1e-5
    )


def test_the_yaw_search_buffers_are_not_stored_in_checkpoints(rectangle):
    model = MeshGAT(rectangle, replace(TINY, yaw_hypotheses=36))
    assert "turned_footprints" not in model.state_dict() and model.yaws.shape == (36,)


def test_images_of_another_size_are_refused(rectangle):
    with pytest.raises(ValueError, match=r"\(B, 1, 32, 32\)"):
        MeshGAT(rectangle, TINY)(torch.rand(1, 1, 64, 64))


def test_message_edges_are_both_directions_and_self_loops():
    source, target = message_edges(3, np.array([[0, 1], [1, 2]]))
    pairs = set(zip(source.tolist(), target.tolist(), strict=True))
    assert pairs == {(0, 1), (1, 0), (1, 2), (2, 1), (0, 0), (1, 1), (2, 2)}


def test_segment_softmax_normalises_over_each_target_like_a_dense_softmax():
    target = torch.tensor([0, 0, 1, 1, 1, 2])
    scores = torch.tensor([[1.0, 2.0, 0.0, 3.0, -1.0, 5.0]]).unsqueeze(-1)
    weights = segment_softmax(scores, target, 3)[0, :, 0]
    expected = torch.cat(
        [
            torch.softmax(torch.tensor([1.0, 2.0]), 0),
            torch.softmax(torch.tensor([0.0, 3.0, -1.0]), 0),
            torch.tensor([1.0]),
        ]
    )
    torch.testing.assert_close(weights, expected)


def test_gatv2_layer_matches_a_per_node_reference():
    torch.manual_seed(0)
    layer = GATv2Layer(in_features=3, hidden=2, heads=2, negative_slope=0.2)
    x = torch.randn(1, 4, 3)
    source, target = message_edges(4, np.array([[0, 1], [1, 2], [2, 3], [0, 3]]))
    out = layer(x, source, target)[0].detach()
    ws = layer.source(x[0]).view(4, 2, 2)
    wt = layer.target(x[0]).view(4, 2, 2)
    for i in range(4):
        neighbours = source[target == i]
        scores = torch.stack(
            [
                (torch.nn.functional.leaky_relu(ws[j] + wt[i], 0.2) * layer.attention).sum(-1)
                for j in neighbours
            ]
        )
        alpha = torch.softmax(scores, dim=0)
        expected = (alpha.unsqueeze(-1) * ws[neighbours]).sum(0).reshape(-1) + layer.bias
        torch.testing.assert_close(out[i], expected.detach())


def test_config_validation_names_the_broken_constraint():
    with pytest.raises(ValueError, match="image_size"):
        MeshGATConfig(image_size=100)
    with pytest.raises(ValueError, match="heads"):
        MeshGATConfig(heads=0)
    with pytest.raises(ValueError, match="yaw_hypotheses"):
        MeshGATConfig(yaw_hypotheses=-1)
    with pytest.raises(ValueError, match="negative_slope"):
        MeshGATConfig(negative_slope=1.0)


@pytest.mark.parametrize("half", [False, True])
def test_checkpoint_round_trip_restores_the_model(rectangle, tmp_path, half):
    model = _trained_looking(MeshGAT(rectangle, TINY))
    path = save_checkpoint(tmp_path / "m.safetensors", model, {"val": {"mve_m": 0.01}}, half=half)
    loaded, card = load_checkpoint(path, rectangle)
    assert card == {"val": {"mve_m": 0.01}}
    assert loaded.config == TINY and not loaded.training
    if half:  # float16 storage: the loaded model is the original with weights rounded
        with torch.no_grad():
            for parameter in model.parameters():
                parameter.copy_(parameter.half().float())
    images = torch.rand(2, 1, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(loaded(images), model(images), atol=1e-6, rtol=0.0)
    assert read_checkpoint_metadata(path)["template"]["n_vertices"] == rectangle.n_vertices


def test_missing_or_corrupt_checkpoints_raise_a_clear_error(rectangle, tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "none.safetensors", rectangle)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00not a header at all")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(garbage, rectangle)
    truncated = tmp_path / "truncated.safetensors"
    save_checkpoint(truncated, MeshGAT(rectangle, TINY))
    truncated.write_bytes(truncated.read_bytes()[:-100])
    with pytest.raises(CheckpointError):
        load_checkpoint(truncated, rectangle)


def test_foreign_safetensors_files_are_refused(rectangle, tmp_path):
    path = tmp_path / "other.safetensors"
    save_file({"weight": torch.zeros(2)}, str(path), metadata={"format": "pt"})
    with pytest.raises(CheckpointError, match="not a rtff-meshgat"):
        load_checkpoint(path, rectangle)


def test_a_checkpoint_for_another_template_is_refused(template, rectangle, tmp_path):
    path = save_checkpoint(tmp_path / "m.safetensors", MeshGAT(rectangle, TINY))
    with pytest.raises(CheckpointError, match="trained for template"):
        load_checkpoint(path, template)


def test_weights_that_do_not_fit_the_stored_config_are_refused(rectangle, tmp_path):
    path = save_checkpoint(tmp_path / "m.safetensors", MeshGAT(rectangle, TINY))
    from safetensors import safe_open
    from safetensors.torch import load_file

    with safe_open(str(path), framework="pt") as handle:
        metadata = handle.metadata()
    config = json.loads(metadata["config"])
    config["encoder_width"] = 8
    metadata["config"] = json.dumps(config)
    save_file(load_file(str(path)), str(path), metadata=metadata)
    with pytest.raises(CheckpointError, match="does not fit its model config"):
        load_checkpoint(path, rectangle)
