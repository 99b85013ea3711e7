import contextlib
import dataclasses
import io
import json

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from app import synthetic_data
from app.cli import main
from app.synthetic_data import (
    MANIPULATIONS,
    GenerateDataConfig,
    MaterialRanges,
    generate_data,
    make_sample,
)
from hardware.sim.materials import MATERIAL_PRESETS
from perception.datasets import DatasetFormatError, DepthMeshDataset, read_template
from perception.provenance import code_version
from perception.rasterize import RasterConfig, rasterize_points
from perception.segmentation import mask_iou
from perception.template import default_template

TEST_VERTICES = 60


@pytest.fixture(scope="module")
def panel():
    return default_template(n_vertices=TEST_VERTICES)


@pytest.fixture(scope="module")
def dataset_200(tmp_path_factory):
    """``rtff generate-data --samples 200`` in the test-size configuration, two workers."""
    out = tmp_path_factory.mktemp("generated") / "data"
    argv = ["generate-data", "--out", str(out), "--samples", "200", "--test-size"]
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main([*argv, "--workers", "2", "--no-progress"]) == 0
    return out, printed.getvalue()


def _small(count=8, seed=0, workers=1, **changes):
    return dataclasses.replace(
        GenerateDataConfig.test_size(count, seed, workers), shard_size=4, **changes
    )


def _files(root):
    """Every file's bytes, the manifest's without ``provenance`` (which run made what, when)."""
    files = {p.name: p.read_bytes() for p in sorted(root.iterdir())}
    manifest = json.loads(files.pop("manifest.json"))
    manifest.pop("provenance")
    return {**files, "manifest.json": json.dumps(manifest, sort_keys=True).encode()}


def _runs(root):
    return json.loads((root / "manifest.json").read_text())["provenance"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory, panel):
    """Eight samples made by one worker."""
    out = tmp_path_factory.mktemp("reference")
    generate_data(out, _small(), panel, progress=False)
    return out


@pytest.mark.slow  # 40-100 s on 2 cores; the smaller runs below cover the same code in make test
def test_generate_data_200_samples(dataset_200):
    dataset_200, printed = dataset_200
    assert "200 samples in" in printed and "samples/s" in printed
    manifest = json.loads((dataset_200 / "manifest.json").read_text())
    assert manifest["complete"] and manifest["count"] == 200
    assert manifest["splits"] == {"train": 160, "val": 20, "test": 20}
    assert [s["count"] for s in manifest["shards"]] == [50, 50, 50, 50]
    assert manifest["header"]["raster"]["resolution"] == 32
    assert manifest["header"]["template"]["n_vertices"] == TEST_VERTICES
    dataset = DepthMeshDataset(dataset_200, "all")
    config = GenerateDataConfig.test_size()
    ranges = config.materials
    kinds = set()
    for item in range(len(dataset)):
        sample = dataset.sample(item)
        kinds.add(sample.manipulation)
        assert sample.depth.shape == (32, 32) and sample.mesh.shape == (TEST_VERTICES, 3)
        assert config.scale_range[0] <= sample.scale <= config.scale_range[1]
        for value, name in zip(sample.material, synthetic_data.RANDOMISED_FIELDS, strict=False):
            low, high = getattr(ranges, name)
            assert low <= value <= high
    assert kinds == set(config.manipulations)
    assert len(DepthMeshDataset(dataset_200, "train")) == 160
    assert read_template(dataset_200).n_vertices == TEST_VERTICES


def _footprint(mesh, faces, raster):
    """Top view of a mesh's triangles on the image grid."""
    half, size = raster.extent_m / 2.0, raster.pixel_size_m
    pixels = np.column_stack([(mesh[:, 0] + half) / size, (half - mesh[:, 1]) / size])
    canvas = np.zeros((raster.resolution, raster.resolution), np.uint8)
    polygons = np.round(pixels[faces] * 16 - 8).astype(np.int32)
    cv2.fillPoly(canvas, list(polygons), 1, cv2.LINE_8, 4)
    return canvas > 0


def _covered(mask, by):
    """Fraction of ``mask`` within one pixel of ``by`` (the pipeline blurs outlines by a pixel)."""
    near = cv2.dilate(by.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return np.count_nonzero(mask & near) / np.count_nonzero(mask)


def _surface_distances(points, mesh, faces, per_edge=6):
    """Distance from each point to a dense sampling of the mesh's triangles."""
    steps = np.arange(per_edge + 1) / per_edge
    a, b = np.meshgrid(steps, steps)
    keep = a + b <= 1.0
    weights = np.column_stack([1.0 - a[keep] - b[keep], a[keep], b[keep]])
    surface = np.einsum("wk,fkd->fwd", weights, mesh[faces]).reshape(-1, 3)
    return cKDTree(surface).query(points)[0]


def test_depth_cloud_and_mesh_share_the_local_frame(panel):
    """``D^SIM`` is the raster of ``Q^SIM``, whose points lie on the true mesh ``M^SIM``."""
    config = dataclasses.replace(
        GenerateDataConfig.test_size(),
        pad_over_fabric=0.0,
        manipulations=("compress", "lift_drop"),
        raster=RasterConfig(resolution=64, fill_radius_m=0.015),
    )
    for index in range(3):
        sample = make_sample(index, config, panel)
        np.testing.assert_allclose(
            rasterize_points(sample.points, config.raster), sample.depth, atol=1e-6
        )
        distances = _surface_distances(sample.points, sample.mesh, panel.faces)
        assert np.median(distances) < 0.005 and np.percentile(distances, 95) < 0.012
        raised = _surface_distances(sample.points, sample.mesh + [0, 0, 0.015], panel.faces)
        assert np.median(raised) > 0.01
        seen = sample.depth > 0
        footprint = _footprint(sample.mesh, panel.faces, config.raster)
        assert _covered(seen, footprint) >= 0.97 and _covered(footprint, seen) >= 0.8
        moved = _footprint(sample.mesh + [0.05, 0, 0], panel.faces, config.raster)
        assert mask_iou(seen, moved) < mask_iou(seen, footprint) - 0.1


def test_same_seed_gives_identical_files_whatever_the_workers(tmp_path, reference, panel):
    generate_data(tmp_path, _small(workers=2), panel, progress=False)
    assert _files(tmp_path) == _files(reference)
    (run,) = _runs(tmp_path)
    assert run["workers"] == 2 and run["count"] == 8 and run["code"] == code_version()


def test_another_seed_gives_other_samples(tmp_path, reference, panel):
    generate_data(tmp_path, _small(count=4, seed=1), panel, progress=False)
    other = DepthMeshDataset(tmp_path, "all").sample(0)
    assert not np.allclose(other.mesh, DepthMeshDataset(reference, "all").sample(0).mesh)


def test_an_interrupted_run_resumes_and_a_dataset_extends(tmp_path, reference, panel):
    generate_data(tmp_path, _small(), panel, progress=False)
    (tmp_path / "shard-00001.npz").unlink()
    (tmp_path / ".shard-00001.npz.123.tmp").write_bytes(b"half a shard")
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    (tmp_path / "manifest.json").write_text(json.dumps(dict(manifest, complete=False)))
    resumed = generate_data(tmp_path, _small(), panel, progress=False)
    assert resumed.generated == 4 and resumed.count == 8
    (tmp_path / ".shard-00001.npz.123.tmp").unlink()
    assert _files(tmp_path) == _files(reference)
    assert len(_runs(tmp_path)) == 2  # the first run and the resumed one
    extended = generate_data(tmp_path, _small(count=10), panel, progress=False)
    assert extended.generated == 2
    assert (tmp_path / "shard-00000.npz").read_bytes() == (
        reference / "shard-00000.npz"
    ).read_bytes()
    assert len(DepthMeshDataset(tmp_path, "all")) == 10
    with pytest.raises(DatasetFormatError, match="another configuration"):
        generate_data(tmp_path, _small(seed=5), panel, progress=False)


def test_a_sample_is_reproducible_from_its_index(reference, panel):
    stored = DepthMeshDataset(reference, "all").sample(5)
    again = make_sample(5, _small(), panel)
    assert again.seed == stored.seed
    np.testing.assert_allclose(again.mesh, stored.mesh, atol=1e-6)


def test_material_ranges_span_presets_and_draws_stay_inside():
    names = ["cotton_heavy", "default"]
    ranges = MaterialRanges.spanning(names, widen=0.1)
    thickness = [MATERIAL_PRESETS[n].thickness_m for n in names]
    assert ranges.thickness_m == pytest.approx((0.9 * min(thickness), 1.1 * max(thickness)))
    assert ranges.base == "cotton_heavy"
    rng = np.random.default_rng(0)
    for _ in range(20):
        material = ranges.draw(rng)
        assert ranges.thickness_m[0] <= material.thickness_m <= ranges.thickness_m[1]
        assert (
            material.table_static_friction == MATERIAL_PRESETS["cotton_heavy"].table_static_friction
        )
    fixed = MaterialRanges.spanning(["default"])
    assert fixed.draw(rng).youngs_modulus_pa == MATERIAL_PRESETS["default"].youngs_modulus_pa


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: GenerateDataConfig(count=0), "count, workers and shard_size"),
        (lambda: GenerateDataConfig(scale_range=(1.1, 0.9)), "scale_range"),
        (lambda: GenerateDataConfig(manipulations=("fold",)), "manipulations"),
        (lambda: GenerateDataConfig(pad_over_fabric=1.5), "pad_over_fabric"),
        (lambda: MaterialRanges(thickness_m=(0.0, 1e-3)), "thickness_m"),
        (lambda: MaterialRanges(poisson_ratio=(0.3, 0.5)), "poisson_ratio"),
        (lambda: MaterialRanges.spanning([]), "at least one material"),
    ],
)
def test_configs_reject_bad_values(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_command_line_options_reach_the_config():
    from app.cli import build_parser
    from app.commands.generate_data import config_from_arguments

    args = build_parser().parse_args(
        [
            "generate-data",
            "--out",
            "x",
            "--samples",
            "30",
            "--resolution",
            "64",
            "--materials",
            "default",
            "--scale-range",
            "0.9",
            "1.2",
            "--manipulations",
            "compress",
            "pad_drag",
            "--shard-size",
            "7",
        ]
    )
    config = config_from_arguments(args)
    assert config.count == 30 and config.shard_size == 7 and config.raster.resolution == 64
    assert config.scale_range == (0.9, 1.2)
    assert config.manipulations == ("compress", "pad_drag")
    assert config.materials.thickness_m == (MATERIAL_PRESETS["default"].thickness_m,) * 2
    assert set(MANIPULATIONS) >= set(config.manipulations)
    default = config_from_arguments(build_parser().parse_args(["generate-data", "--out", "x"]))
    assert default.raster.resolution == 128 and default.materials == MaterialRanges()


def test_command_reports_a_bad_option_without_a_traceback(tmp_path, capsys):
    argv = ["generate-data", "--out", str(tmp_path), "--test-size", "--manipulations", "fold"]
    assert main(argv) == 2
    assert "--manipulations (manipulations): must be a non-empty subset" in capsys.readouterr().err


def test_a_pattern_piece_can_be_the_panel_and_a_piece_needs_a_template(tmp_path, capsys):
    from pattern_files import tee_pattern

    pattern = tee_pattern(tmp_path / "tee.dxf")
    argv = ["generate-data", "--out", str(tmp_path / "data"), "--samples", "2", "--test-size"]
    assert main([*argv, "--template", str(pattern), "--piece", "SLEEVE", "--size", "S"]) == 0
    manifest = json.loads((tmp_path / "data" / "manifest.json").read_text())
    assert manifest["header"]["template"]["name"] == "tee_SLEEVE_S"
    other = ["generate-data", "--out", str(tmp_path / "other"), "--samples", "2", "--test-size"]
    assert main([*other, "--piece", "SLEEVE"]) == 2
    assert "pass --template" in capsys.readouterr().err


def test_random_panels_make_one_dataset_per_drawn_outline(tmp_path, capsys):
    from perception.datasets import read_template
    from perception.random_outlines import random_outline

    out = tmp_path / "panels"
    argv = ["generate-data", "--out", str(out), "--samples", "5", "--test-size", "--no-progress"]
    assert main([*argv, "--random-panels", "2", "--panel-seed", "7", "--seed", "3"]) == 0
    names = [random_outline(7).name, random_outline(8).name]
    assert sorted(p.name for p in out.iterdir()) == sorted(names)
    for k, name in enumerate(names):
        manifest = json.loads((out / name / "manifest.json").read_text())
        assert manifest["count"] == 3 and manifest["header"]["generator"]["seed"] == 3 + k
        assert read_template(out / name).name == name
    assert "panel 2/2: " + names[1] in capsys.readouterr().out
    assert main([*argv, "--random-panels", "2", "--template", "x.dxf"]) == 2
    assert "leave out --template" in capsys.readouterr().err
