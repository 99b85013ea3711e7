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
    is_flipped,
    load_checkpoint,
    neighbour_table,
    read_checkpoint_metadata,
    rigid_yaw,
    rotate_images,
    save_checkpoint,
    wrap_angle,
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


def test_neighbour_table_lists_each_node_then_its_neighbours_and_pads_the_rest():
    neighbours, padding = neighbour_table(4, np.array([[0, 1], [1, 2], [1, 3]]))
    assert neighbours.tolist() == [[0, 1, 0, 0], [1, 0, 2, 3], [2, 1, 2, 2], [3, 1, 3, 3]]
    real = torch.isfinite(padding)
    assert real.tolist() == [
        [True, True, False, False],
        [True, True, True, True],
        [True, True, False, False],
        [True, True, False, False],
    ]
    assert torch.all(padding[real] == 0.0) and torch.all(padding[~real] == -torch.inf)


def test_gatv2_layer_matches_a_per_node_reference():
    torch.manual_seed(0)
    layer = GATv2Layer(in_features=3, hidden=2, heads=2, negative_slope=0.2)
    x = torch.randn(2, 4, 3)
    edges = np.array([[0, 1], [1, 2], [2, 3], [0, 3]])
    out = layer(x, *neighbour_table(4, edges)).detach()
    senders = {
        i: [i] + [int(b if a == i else a) for a, b in edges if i in (a, b)] for i in range(4)
    }
    for sample in range(2):
        ws = layer.source(x[sample]).view(4, 2, 2)
        wt = layer.target(x[sample]).view(4, 2, 2)
        for i in range(4):
            heard = senders[i]
            scores = torch.stack(
                [
                    (torch.nn.functional.leaky_relu(ws[j] + wt[i], 0.2) * layer.attention).sum(-1)
                    for j in heard
                ]
            )
            alpha = torch.softmax(scores, dim=0)
            expected = (alpha.unsqueeze(-1) * ws[heard]).sum(0).reshape(-1) + layer.bias
            torch.testing.assert_close(out[sample, i], expected.detach())


def test_gatv2_gradients_ignore_the_padding_slots():
    torch.manual_seed(1)
    layer = GATv2Layer(in_features=3, hidden=2, heads=1, negative_slope=0.2)
    x = torch.randn(1, 3, 3, requires_grad=True)
    layer(x, *neighbour_table(3, np.array([[0, 1], [1, 2]]))).square().sum().backward()
    assert torch.all(torch.isfinite(x.grad)) and torch.all(torch.isfinite(layer.attention.grad))


def test_config_validation_names_the_broken_constraint():
    with pytest.raises(ValueError, match="image_size"):
        MeshGATConfig(image_size=100)
    with pytest.raises(ValueError, match="heads"):
        MeshGATConfig(heads=0)
    with pytest.raises(ValueError, match="yaw_hypotheses"):
        MeshGATConfig(yaw_hypotheses=-1)
    with pytest.raises(ValueError, match="negative_slope"):
        MeshGATConfig(negative_slope=1.0)
    with pytest.raises(ValueError, match="frame_peaks"):
        MeshGATConfig(frame_peaks=0)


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
    with pytest.raises(CheckpointError, match="trained for the panel .rectangle"):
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


def _turn(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.column_stack(
        [c * points[:, 0] - s * points[:, 1], s * points[:, 0] + c * points[:, 1]]
    )


@pytest.mark.parametrize(("panel_deg", "turn_deg"), [(100.0, 100.0), (250.0, 40.0), (30.0, -60.0)])
def test_rotate_images_turns_a_panel_at_yaw_theta_to_theta_minus_yaw(template, panel_deg, turn_deg):
    model = MeshGAT(template, replace(TINY, image_size=64))
    image = model._footprint(template, np.radians(panel_deg)).astype(np.float32)
    turned = rotate_images(
        torch.from_numpy(image)[None, None], torch.tensor([np.radians(turn_deg)])
    )
    expected = model._footprint(template, np.radians(panel_deg - turn_deg)).astype(bool)
    got = turned[0, 0].numpy() > 0.5
    assert (got & expected).sum() / (got | expected).sum() > 0.93


def test_rigid_yaw_recovers_the_turn_of_a_shifted_deformed_panel(template):
    rest = torch.as_tensor(template.vertices, dtype=torch.float32)
    for angle in (0.3, -2.5, 3.0):
        mesh = rest.clone()
        mesh[:, :2] = torch.as_tensor(_turn(template.vertices, angle), dtype=torch.float32) + 0.1
        mesh[:, 2] = 0.02 * torch.sin(10 * rest[:, 0])
        assert float(rigid_yaw(rest, mesh[None])[0]) == pytest.approx(angle, abs=1e-5)
    assert float(wrap_angle(torch.tensor(3 * np.pi / 2))) == pytest.approx(-np.pi / 2)
    frames, truth = torch.tensor([0.0, 1.0, 3.0, -3.0]), torch.tensor([1.5, -0.6, -2.5, 1.5])
    assert is_flipped(frames, truth).tolist() == [False, True, False, True]


def test_predictions_turn_with_the_image_when_the_frame_turns_with_it(template):
    model = _trained_looking(MeshGAT(template, TINY), seed=3)
    image = torch.rand(1, 1, 32, 32)
    yaw = torch.tensor([0.4])
    quarter = torch.rot90(image, 1, dims=(2, 3))  # counter-clockwise seen from above
    with torch.no_grad():
        base = model.forward_rounds(image, yaw)[-1][0].numpy()
        turned = model.forward_rounds(quarter, yaw + np.pi / 2)[-1][0].numpy()
    np.testing.assert_allclose(turned[:, :2], _turn(base, np.pi / 2), atol=1e-4)
    np.testing.assert_allclose(turned[:, 2], base[:, 2], atol=1e-5)


def test_candidate_frames_are_the_search_peaks_then_the_same_turned_by_180_degrees(template):
    model = MeshGAT(template, replace(TINY, image_size=64, yaw_hypotheses=72, frame_peaks=3))
    image = torch.from_numpy(model._footprint(template, np.radians(100.0)).astype(np.float32))
    candidates = model.candidate_yaws(image[None, None] * 0.2)[0]
    assert candidates.shape == (6,)
    assert float(candidates[0]) == pytest.approx(float(model.initial_yaw(image[None, None])[0]))
    turn = wrap_angle(candidates[3:] - candidates[:3] - np.pi).abs()
    assert float(turn.max()) < 1e-5
    unturned = MeshGAT(template, TINY).candidate_yaws(torch.rand(2, 1, 32, 32))
    assert unturned.shape == (2, 2) and float(wrap_angle(unturned[:, 1] - np.pi).abs().max()) < 1e-6


def test_the_canonical_frame_is_the_candidate_the_scorer_finds_most_upright(template):
    model = MeshGAT(template, replace(TINY, image_size=64, yaw_hypotheses=72)).eval()
    image = torch.from_numpy(model._footprint(template, np.radians(100.0)).astype(np.float32))
    image = image[None, None] * 0.2
    candidates = model.candidate_yaws(image)[0]
    assert float(model.canonical_yaw(image)[0]) == pytest.approx(float(candidates[0]))  # ties
    calls = []

    def upright_at(turned, footprint):  # a scorer that likes the 4th candidate only
        calls.append(len(turned))
        logits = torch.zeros(len(turned))
        logits[3] = 1.0
        return logits

    model.orientation.forward = upright_at
    chosen = float(model.canonical_yaw(image)[0])
    assert chosen == pytest.approx(float(candidates[3])) and calls == [len(candidates)]
    start = model.forward_rounds(image)[0][0]
    np.testing.assert_allclose(
        start[:, :2].detach().numpy(), _turn(template.vertices, chosen), atol=1e-5
    )


def test_a_batch_gives_each_sample_what_it_gives_alone(template):
    model = _trained_looking(MeshGAT(template, TINY), seed=5)
    images = torch.rand(3, 1, 32, 32)
    yaws = torch.tensor([0.0, 1.0, -2.0])
    with torch.no_grad():
        batched = model.forward_rounds(images, yaws)[-1]
        alone = [model.forward_rounds(images[i : i + 1], yaws[i : i + 1])[-1][0] for i in range(3)]
    torch.testing.assert_close(batched, torch.stack(alone), atol=1e-5, rtol=0.0)
