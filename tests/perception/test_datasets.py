import json

import numpy as np
import pytest
import shapely
import torch
from shapely import contains_xy

from perception import datasets
from perception.datasets import (
    Compose,
    DatasetFormatError,
    DatasetWriter,
    DepthMeshDataset,
    GaussianDepthNoise,
    PixelZVariation,
    RandomOcclusion,
    RandomRotation,
    Sample,
    occlude,
    read_manifest,
    read_template,
    rotate,
    split_of,
    template_header,
    training_augmentation,
)
from perception.metrics import place_mesh
from perception.rasterize import RasterConfig, rasterize_points

RASTER = RasterConfig(resolution=64, extent_m=0.8)


def _panel_image(template, raster=RASTER, yaw=0.3):
    mesh = place_mesh(template.vertices, 0.0, 0.0, yaw)
    mesh[:, 2] = 0.02 * np.exp(-np.sum((mesh[:, :2] - [0.1, 0.05]) ** 2, axis=1) / 0.002)
    footprint = shapely.union_all(shapely.polygons(mesh[template.faces][:, :, :2]))
    centres = raster.pixel_centres()
    inside = contains_xy(footprint, centres[..., 0], centres[..., 1])
    image = np.zeros(inside.shape, np.float32)
    image[inside] = raster.floor
    dense = np.vstack([mesh, np.column_stack([centres[inside], np.zeros(inside.sum())])])
    return np.maximum(image, rasterize_points(dense, raster)), mesh


def _header(template, raster=RASTER):
    return {
        "template": template_header(template),
        "raster": datasets.raster_header(raster),
        "camera": {},
        "material_fields": ["thickness_m"],
        "manipulations": ["drag", "drop"],
        "generator": {"seed": 3},
    }


def _samples(rectangle, indices, raster=RASTER):
    image, mesh = _panel_image(rectangle, raster)
    return [
        Sample(
            index=i,
            seed=100 + i,
            depth=image,
            mesh=mesh + [0.0, 0.0, 0.001 * i],
            points=np.full((3 + i, 3), 0.01 * i),
            offset=np.array([0.1 * i, 0.0, 0.0]),
            material=np.array([0.0003]),
            scale=1.0,
            manipulation="drag" if i % 2 else "drop",
        )
        for i in indices
    ]


def test_split_is_80_10_10_by_index():
    splits = [split_of(i) for i in range(1000)]
    assert splits.count("train") == 800
    assert splits.count("val") == 100
    assert splits.count("test") == 100


def test_writer_reader_round_trip_and_manifest(tmp_path, rectangle):
    writer = DatasetWriter(tmp_path, _header(rectangle), count=25, shard_size=10)
    assert writer.n_shards == 3
    assert writer.shard_range(2) == range(20, 25)
    for shard in range(writer.n_shards):
        writer.write(shard, _samples(rectangle, writer.shard_range(shard)))
    manifest = writer.finish()
    assert manifest["complete"]
    assert manifest["splits"] == {"train": 21, "val": 2, "test": 2}
    assert json.loads((tmp_path / "manifest.json").read_text()) == manifest
    everything = DepthMeshDataset(tmp_path, "all")
    assert len(everything) == 25
    stored = everything.sample(13)
    expected = _samples(rectangle, [13])[0]
    assert stored.index == 13 and stored.seed == 113 and stored.manipulation == "drag"
    np.testing.assert_allclose(stored.mesh, expected.mesh, atol=1e-7)
    np.testing.assert_allclose(stored.points, expected.points, atol=1e-7)
    np.testing.assert_allclose(stored.depth, expected.depth, atol=1e-3)
    np.testing.assert_allclose(stored.offset, expected.offset)
    item = everything[13]
    assert item["depth"].shape == (1, 64, 64) and item["depth"].dtype == torch.float32
    assert item["mesh"].shape == (rectangle.n_vertices, 3)
    np.testing.assert_allclose(item["keypoints"], item["mesh"][rectangle.keypoint_indices])
    assert len(DepthMeshDataset(tmp_path, "test")) == 2
    assert [int(DepthMeshDataset(tmp_path, "val")[k]["index"]) for k in range(2)] == [8, 18]


def test_writer_resumes_and_refuses_another_configuration(tmp_path, rectangle):
    header = _header(rectangle)
    writer = DatasetWriter(tmp_path, header, count=20, shard_size=10)
    writer.write(0, _samples(rectangle, range(10)))
    resumed = DatasetWriter(tmp_path, header, count=20, shard_size=10)
    assert resumed.is_done(0) and not resumed.is_done(1)
    with pytest.raises(DatasetFormatError, match="missing"):
        resumed.finish()
    with pytest.raises(DatasetFormatError, match="incomplete"):
        DepthMeshDataset(tmp_path)
    other = dict(header, generator={"seed": 4})
    with pytest.raises(DatasetFormatError, match="another configuration"):
        DatasetWriter(tmp_path, other, count=20, shard_size=10)
    with pytest.raises(ValueError, match="must hold samples"):
        resumed.write(1, _samples(rectangle, range(5)))


def test_template_is_stored_with_the_dataset_and_checked(tmp_path, rectangle, template):
    header = _header(rectangle)
    DatasetWriter(tmp_path, header, count=5, shard_size=5, template=rectangle)
    stored = read_template(tmp_path)
    np.testing.assert_array_equal(stored.vertices, rectangle.vertices)
    np.testing.assert_array_equal(stored.faces, rectangle.faces)
    np.testing.assert_array_equal(stored.edges, rectangle.edges)
    assert stored.keypoints == rectangle.keypoints and stored.name == rectangle.name
    with pytest.raises(ValueError, match="does not match"):
        DatasetWriter(tmp_path / "other", header, count=5, shard_size=5, template=template)
    with pytest.raises(DatasetFormatError, match="no template.npz"):
        read_template(tmp_path / "other")
    mismatched = tmp_path / "mismatched"
    DatasetWriter(mismatched, header, count=5, shard_size=5)
    datasets.write_template(mismatched, rectangle.scaled(2.0))
    with pytest.raises(DatasetFormatError, match="not the template"):
        read_template(mismatched)


def test_a_directory_without_manifest_is_a_clear_error(tmp_path):
    with pytest.raises(DatasetFormatError, match="manifest.json is missing"):
        DepthMeshDataset(tmp_path)


@pytest.mark.parametrize("fraction", [0.05, 0.2, 0.4, 0.6])
@pytest.mark.parametrize("seed", range(3))
def test_occlusion_hides_the_requested_fraction_within_2_percent(template, fraction, seed):
    image, _ = _panel_image(template, RasterConfig(resolution=128))
    occluded, occluder = occlude(image, fraction, np.random.default_rng(seed))
    fabric = image > 0
    hidden = np.count_nonzero(fabric & ~(occluded > 0)) / np.count_nonzero(fabric)
    assert abs(hidden - fraction) <= 0.02
    assert np.count_nonzero(occluded[occluder]) == 0
    np.testing.assert_array_equal(occluded[~occluder], image[~occluder])


@pytest.mark.parametrize("shape", datasets.OCCLUDER_SHAPES)
def test_every_occluder_shape_draws_and_hits_the_fraction(template, shape):
    image, _ = _panel_image(template, RasterConfig(resolution=128))
    occluded, occluder = occlude(image, 0.3, np.random.default_rng(1), shapes=(shape,))
    fabric = image > 0
    hidden = np.count_nonzero(fabric & ~(occluded > 0)) / np.count_nonzero(fabric)
    assert abs(hidden - 0.3) <= 0.02
    assert occluder.any()


def test_rotation_keeps_mesh_and_depth_consistent(template):
    raster = RasterConfig(resolution=128)
    image, mesh = _panel_image(template, raster, yaw=0.0)
    for angle in (np.pi / 2, 0.7, -2.0):
        turned_image, turned_mesh = rotate(image, mesh, angle)
        expected, _ = _panel_image(template, raster, yaw=angle)
        a, b = turned_image > 0, expected > 0
        assert (a & b).sum() / (a | b).sum() >= 0.95
        rendered = rasterize_points(turned_mesh, RasterConfig(resolution=128, fill_radius_m=0.0))
        peak_rendered = np.unravel_index(np.argmax(rendered), rendered.shape)
        peak_rotated = np.unravel_index(np.argmax(turned_image), turned_image.shape)
        assert np.abs(np.subtract(peak_rendered, peak_rotated)).max() <= 2


def test_quarter_turn_moves_plus_x_to_plus_y():
    raster = RasterConfig(resolution=16, fill_radius_m=0.0)
    image = rasterize_points(np.array([[0.3, 0.0, 0.0]]), raster)
    turned, mesh = rotate(image, np.array([[0.3, 0.0, 0.0]]), np.pi / 2)
    np.testing.assert_allclose(mesh, [[0.0, 0.3, 0.0]], atol=1e-12)
    np.testing.assert_array_equal(turned > 0, rasterize_points(mesh, raster) > 0)


def test_noise_and_z_variation_change_only_fabric_pixels(template):
    image, mesh = _panel_image(template)
    for transform in (GaussianDepthNoise(0.002, RASTER), PixelZVariation(0.004, 3.0, RASTER)):
        out, same_mesh = transform(image, mesh, np.random.default_rng(0))
        assert same_mesh is mesh
        np.testing.assert_array_equal(out > 0, image > 0)
        assert out.max() <= 1.0 and out[out > 0].min() >= RASTER.floor
        change = RASTER.decode(out[image > 0]) - RASTER.decode(image[image > 0])
        assert 0.0005 < np.std(change) < 0.006


def test_pixel_z_variation_is_spatially_correlated(template):
    image = np.full((64, 64), 0.5, np.float32)
    out, _ = PixelZVariation(0.004, 4.0, RASTER)(image, None, np.random.default_rng(0))
    delta = out - image
    neighbour = np.corrcoef(delta[:, :-1].reshape(-1), delta[:, 1:].reshape(-1))[0, 1]
    assert neighbour > 0.8


def test_augmentations_are_reproducible_per_seed(template):
    image, mesh = _panel_image(template)
    compose = training_augmentation(RASTER)
    assert isinstance(compose, Compose)
    a = compose(image, mesh, np.random.default_rng([1, 0, 5]))
    b = compose(image, mesh, np.random.default_rng([1, 0, 5]))
    c = compose(image, mesh, np.random.default_rng([1, 1, 5]))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_dataset_augments_per_epoch(tmp_path, rectangle):
    writer = DatasetWriter(tmp_path, _header(rectangle), count=10, shard_size=10)
    writer.write(0, _samples(rectangle, range(10)))
    writer.finish()
    dataset = DepthMeshDataset(tmp_path, "train", RandomRotation(), seed=7)
    first = dataset[0]["mesh"]
    assert torch.equal(first, dataset[0]["mesh"])
    dataset.set_epoch(1)
    assert not torch.equal(first, dataset[0]["mesh"])
    plain = DepthMeshDataset(tmp_path, "train")
    assert torch.allclose(plain[0]["mesh"].norm(dim=1), first.norm(dim=1), atol=1e-5)


@pytest.mark.parametrize(
    "build",
    [
        lambda: RandomOcclusion(fraction=(0.5, 0.2)),
        lambda: RandomOcclusion(shapes=("star",)),
        lambda: RandomRotation(4.0),
        lambda: GaussianDepthNoise(-1.0),
        lambda: PixelZVariation(0.001, 0.0),
    ],
)
def test_augmentation_configs_reject_bad_values(build):
    with pytest.raises(ValueError):
        build()


def test_every_run_of_a_generation_is_listed_in_the_manifest(rectangle, tmp_path):
    header = _header(rectangle)
    DatasetWriter(tmp_path, header, count=10, shard_size=10, provenance={"run": 1})
    resumed = DatasetWriter(tmp_path, header, count=10, shard_size=10, provenance={"run": 2})
    resumed.write(0, _samples(rectangle, range(10)))
    assert resumed.finish()["provenance"] == [{"run": 1}, {"run": 2}]
    assert read_manifest(tmp_path)["provenance"] == [{"run": 1}, {"run": 2}]
