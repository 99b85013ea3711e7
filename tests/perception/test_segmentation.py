import importlib.util
from dataclasses import replace

import cv2
import numpy as np
import pytest
from perception_fixtures import Pad, bump, rectangle, render

from hardware.interfaces import ArmState, RgbdFrame
from perception.segmentation import (
    WHOLE_IMAGE,
    GeometricSegmenter,
    GeometricSegmenterConfig,
    PadFootprint,
    Plane,
    Sam2Segmenter,
    Sam2UnavailableError,
    Segmenter,
    _clean_window,
    clean_mask,
    fit_plane_ransac,
    mask_iou,
)

HAS_SAM2 = importlib.util.find_spec("sam2") is not None


def test_ransac_recovers_a_tilted_plane_among_outliers():
    rng = np.random.default_rng(0)
    normal = np.array([0.05, -0.03, 1.0])
    normal /= np.linalg.norm(normal)
    xy = rng.uniform(-0.5, 0.5, (3000, 2))
    z = -(normal[0] * xy[:, 0] + normal[1] * xy[:, 1] + 0.02) / normal[2]
    plane_points = np.column_stack([xy, z + rng.normal(0, 0.0005, 3000)])
    clutter = rng.uniform([-0.5, -0.5, 0.0], [0.5, 0.5, 0.3], (1500, 3))
    plane, inliers = fit_plane_ransac(np.vstack([plane_points, clutter]), 0.003, 100, rng)
    np.testing.assert_allclose(plane.normal, normal, atol=2e-3)
    assert plane.offset == pytest.approx(0.02, abs=1e-3)
    assert inliers[:3000].mean() > 0.99
    assert inliers[3000:].mean() < 0.05


def test_plane_heights_are_signed_and_normal_points_up():
    plane = Plane.through(np.array([[0, 0, 0.0], [1, 0, 0.0], [0, 1, 0.0], [1, 1, 0.0]]))
    assert plane.normal[2] == pytest.approx(1.0)
    np.testing.assert_allclose(
        plane.heights(np.array([[0.3, 0.3, 0.02], [0, 0, -0.01]])), [0.02, -0.01]
    )


def test_ransac_rejects_too_few_points():
    with pytest.raises(ValueError, match=">= 3 points"):
        fit_plane_ransac(np.zeros((2, 3)))


def _scene(seed: int):
    rng = np.random.default_rng(seed)
    cx, cy, yaw = rng.uniform(-0.1, 0.1), rng.uniform(-0.08, 0.08), rng.uniform(-np.pi, np.pi)
    footprint = rectangle(cx, cy, 0.4, 0.3, yaw)
    height = bump(cx + 0.05, cy - 0.03, rng.uniform(0.0, 0.05), 0.04)
    pads = [Pad(cx - 0.1, cy + 0.02, 0.035, 0.025), Pad(cx + 0.1, cy - 0.02, 0.035, 0.025)]
    frame, labels = render(footprint, height, pads, noise_m=0.0005, seed=seed)
    arms = [ArmState(position=[p.x, p.y, 0.0]) for p in pads]
    return frame, labels, arms


@pytest.mark.parametrize("seed", range(5))
def test_geometric_segmenter_finds_the_fabric_without_the_pads(seed):
    frame, labels, arms = _scene(seed)
    segmenter = GeometricSegmenter()
    assert isinstance(segmenter, Segmenter)
    mask = segmenter.segment(frame, arms)
    assert mask_iou(mask, labels == 1) >= 0.97
    assert not (mask & (labels == 2)).any()


def test_pad_poses_remove_pads_that_colour_alone_would_keep():
    """A pad the colour of the fabric is removed only through its pose."""
    frame, labels, arms = _scene(1)
    rgb = frame.rgb.copy()
    rgb[labels == 2] = rgb[labels == 1].mean(axis=0).astype(np.uint8)
    coloured = RgbdFrame(rgb, frame.depth, frame.intrinsics, frame.camera_to_world)
    segmenter = GeometricSegmenter()
    without_poses = segmenter.segment(coloured)
    with_poses = segmenter.segment(coloured, arms)
    assert (without_poses & (labels == 2)).sum() > 0.5 * (labels == 2).sum()
    assert not (with_poses & (labels == 2)).any()
    assert mask_iou(with_poses, labels == 1) >= 0.97


def test_height_cue_when_the_fabric_has_the_table_colour():
    footprint = rectangle(0.0, 0.0, 0.3, 0.25)
    frame, labels = render(footprint, lambda x, y: 0.02 + 0.0 * x)
    rgb = np.full_like(frame.rgb, 190)
    plain = RgbdFrame(rgb, frame.depth, frame.intrinsics, frame.camera_to_world)
    mask = GeometricSegmenter().segment(plain)
    assert mask_iou(mask, labels == 1) >= 0.95


def test_arm_links_above_the_fabric_range_are_removed():
    footprint = rectangle(0.0, 0.0, 0.4, 0.3)
    high = [Pad(0.0, 0.0, 0.06, 0.3)]
    frame, labels = render(footprint, pads=high)
    rgb = frame.rgb.copy()
    rgb[labels == 2] = rgb[labels == 1].mean(axis=0).astype(np.uint8)
    blue_arm = RgbdFrame(rgb, frame.depth, frame.intrinsics, frame.camera_to_world)
    mask = GeometricSegmenter(GeometricSegmenterConfig(max_fabric_height_m=0.15)).segment(blue_arm)
    assert not (mask & (labels == 2)).any()
    assert mask_iou(mask, labels == 1) >= 0.97


def test_rectangular_pad_footprint_follows_yaw():
    footprint = PadFootprint(size_m=(0.1, 0.02), margin_m=0.0)
    arm = ArmState(position=[0.0, 0.0, 0.0], orientation=[0.0, 0.0, np.pi / 2])
    inside = footprint.contains(np.array([[0.0, 0.04], [0.04, 0.0]]), arm)
    np.testing.assert_array_equal(inside, [True, False])


def test_segmentation_is_deterministic():
    frame, _, arms = _scene(3)
    np.testing.assert_array_equal(
        GeometricSegmenter().segment(frame, arms), GeometricSegmenter().segment(frame, arms)
    )


@pytest.mark.parametrize(
    "kwargs",
    [
        {"plane_threshold_m": 0.0},
        {"min_raised_height_m": 0.2},
        {"min_component_fraction": 2.0},
        {"border_px": 0},
        {"max_hole_px": -1},
    ],
)
def test_segmenter_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        GeometricSegmenterConfig(**kwargs)


def test_pad_footprint_rejects_bad_sizes():
    with pytest.raises(ValueError, match="size_m"):
        PadFootprint(size_m=(0.1, -0.1))


def test_sam2_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="never downloads"):
        Sam2Segmenter(tmp_path / "missing.pt")


@pytest.mark.skipif(HAS_SAM2, reason="sam2 is installed; the missing-package error cannot occur")
def test_sam2_missing_package_is_a_clear_error(tmp_path):
    checkpoint = tmp_path / "sam2.pt"
    checkpoint.write_bytes(b"not used")
    with pytest.raises(Sam2UnavailableError, match="pip install sam2"):
        Sam2Segmenter(checkpoint)


@pytest.mark.skipif(not HAS_SAM2, reason="the optional sam2 package is not installed")
def test_sam2_segmenter_runs_with_a_user_checkpoint():
    import os

    checkpoint = os.environ.get("RTFF_SAM2_CHECKPOINT")
    if not checkpoint:
        pytest.skip("set RTFF_SAM2_CHECKPOINT to a SAM2 checkpoint to run this test")
    frame, labels, arms = _scene(0)
    mask = Sam2Segmenter(checkpoint).segment(frame, arms)
    assert mask_iou(mask, labels == 1) >= 0.9


def _simulated_frames(template, count: int):
    """Frames of the simulator's camera: wrinkled panels with both pads (and arms) over them."""
    from hardware.sim import shapes
    from hardware.sim.camera import CameraConfig, SimCamera, StaticScene
    from perception.metrics import place_mesh

    rng = np.random.default_rng(42)
    for k in range(count):
        vertices = place_mesh(
            template.vertices,
            rng.uniform(-0.1, 0.1),
            rng.uniform(-0.08, 0.08),
            rng.uniform(-np.pi, np.pi),
        )
        vertices[:, 2] += 0.0005
        for _ in range(3):
            centre = vertices[rng.integers(len(vertices)), :2]
            distance2 = np.sum((vertices[:, :2] - centre) ** 2, axis=1)
            vertices[:, 2] += rng.uniform(0.0, 0.05) * np.exp(-distance2 / (2 * 0.03**2))
        meshes, arms = [], []
        picks = rng.choice(template.boundary.size, 2, replace=False)
        for pick, base in zip(picks, ((-0.7, 0.0, 0.9), (0.7, 0.0, 0.9)), strict=True):
            inward = vertices[:, :2].mean(axis=0) - vertices[template.boundary[pick], :2]
            centre = vertices[template.boundary[pick]].copy()
            centre[:2] += 0.06 * inward / np.linalg.norm(inward)
            centre[2] = 0.001
            meshes.append(shapes.pad(centre, 0.0, 0.035, 0.02))
            meshes += shapes.arm_links(
                centre + [0, 0, 0.02], np.array(base), shapes.ArmLinkGeometry()
            )
            arms.append(ArmState(position=centre))
        meshes.append(shapes.fabric(vertices, template.faces, template.vertices[:, :2]))
        meshes.append(shapes.table((1.6, 1.2)))
        camera = SimCamera(CameraConfig(), StaticScene(tuple(meshes)), seed=k)
        camera.connect()
        yield camera.read(), camera.render().labels, arms


def test_segmentation_iou_on_50_simulated_frames_with_both_pads_over_the_fabric(template):
    from hardware.sim.render import LABEL_FABRIC, LABEL_ROBOT

    segmenter = GeometricSegmenter()
    ious = []
    for frame, labels, arms in _simulated_frames(template, 50):
        assert (labels == LABEL_ROBOT).any()
        mask = segmenter.segment(frame, arms)
        ious.append(mask_iou(mask, labels == LABEL_FABRIC))
        assert not (mask & (labels == LABEL_ROBOT)).any()
    assert min(ious) >= 0.97, f"IoU per frame: {np.round(ious, 3).tolist()}"


def test_cleaning_on_the_bounding_box_equals_cleaning_the_whole_image():
    config = GeometricSegmenterConfig()
    rng = np.random.default_rng(0)
    for _ in range(100):
        mask = np.zeros((120, 160), np.uint8)
        for _ in range(rng.integers(1, 6)):  # discs, some cut by the image border
            centre, radius = rng.integers(0, [160, 120]), int(rng.integers(2, 40))
            cv2.circle(mask, (int(centre[0]), int(centre[1])), radius, 1, -1)
        mask = mask.astype(bool) & (rng.random(mask.shape) > rng.uniform(0.0, 0.3))  # holes
        np.testing.assert_array_equal(clean_mask(mask, config), _clean_window(mask, config))
    assert not clean_mask(np.zeros((4, 4), bool), config).any()


def test_with_round_pads_sets_the_radius_and_keeps_the_margin():
    config = GeometricSegmenterConfig(pad=PadFootprint((0.05, 0.03), margin_m=0.006))
    round_pads = config.with_round_pads(0.025)
    assert round_pads.pad == PadFootprint(0.025, margin_m=0.006)
    assert round_pads.plane_iterations == config.plane_iterations


def test_measuring_the_colour_window_only_gives_the_mask_of_the_whole_image(template, monkeypatch):
    import perception.segmentation as segmentation

    frames = list(_simulated_frames(template, 8))
    windowed = [GeometricSegmenter().segment(frame, arms) for frame, _, arms in frames]
    monkeypatch.setattr(segmentation, "_bounding_window", lambda mask, margin: WHOLE_IMAGE)
    for (frame, _, arms), mask in zip(frames, windowed, strict=True):
        np.testing.assert_array_equal(GeometricSegmenter().segment(frame, arms), mask)


def test_a_frame_without_depth_is_refused_whatever_its_colour():
    frame, _, arms = _scene(0)
    blind = replace(frame, depth=np.zeros_like(frame.depth))
    with pytest.raises(ValueError, match="fewer than 3 depth returns"):
        GeometricSegmenter().segment(blind, arms)


TABLE_MODEL = GeometricSegmenterConfig(colour_model="table")


def _recoloured(frame, labels, fabric_rgb):
    """The frame with its fabric pixels given ``fabric_rgb`` ((H, W, 3) or one colour)."""
    rgb = frame.rgb.copy()
    fabric = labels == 1
    rgb[fabric] = np.broadcast_to(np.asarray(fabric_rgb, np.uint8), rgb.shape)[fabric]
    return RgbdFrame(rgb, frame.depth, frame.intrinsics, frame.camera_to_world)


def test_the_table_colour_model_keeps_every_colour_of_a_printed_fabric():
    frame, labels, arms = _scene(2)
    rows = np.arange(frame.rgb.shape[0])[:, None, None]
    stripes = np.where((rows // 6) % 2 == 0, [52, 96, 168], [180, 176, 150])  # near the table
    printed = _recoloured(frame, labels, np.broadcast_to(stripes, frame.rgb.shape))
    cluster = GeometricSegmenter().segment(printed, arms)
    table = GeometricSegmenter(TABLE_MODEL).segment(printed, arms)
    assert mask_iou(cluster, labels == 1) < 0.8
    assert mask_iou(table, labels == 1) >= 0.95 and not (table & (labels == 2)).any()


def test_the_table_colour_model_tells_a_darker_fabric_of_the_table_chroma():
    footprint = rectangle(0.0, 0.0, 0.3, 0.25)
    frame, labels = render(footprint)  # flat: no height cue
    darker = _recoloured(frame, labels, [98, 95, 89])  # the table's colour at half the light
    assert mask_iou(GeometricSegmenter(TABLE_MODEL).segment(darker), labels == 1) >= 0.95


def test_the_table_colour_model_falls_back_to_height_for_a_fabric_of_the_table_colour():
    footprint = rectangle(0.0, 0.0, 0.3, 0.25)
    frame, labels = render(footprint, lambda x, y: 0.02 + 0.0 * x)
    plain = RgbdFrame(
        np.full_like(frame.rgb, 190), frame.depth, frame.intrinsics, frame.camera_to_world
    )
    assert mask_iou(GeometricSegmenter(TABLE_MODEL).segment(plain), labels == 1) >= 0.95


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"colour_model": "kmeans"}, "colour_model must be one of fabric_cluster, table"),
        ({"table_chroma_bin": 3}, "table_chroma_bin must be a power of two"),
        ({"table_lightness_bin": 256}, "table_lightness_bin must be a power of two"),
        ({"table_min_count": 0}, "table_min_count >= 1"),
    ],
)
def test_table_colour_model_settings_are_checked(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GeometricSegmenterConfig(**kwargs)
