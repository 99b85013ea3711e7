import numpy as np
import pytest
from perception_fixtures import bump, rectangle, render, small_intrinsics, top_down_camera

from hardware.interfaces import CameraIntrinsics, RgbdFrame
from perception.pointcloud import (
    Centralisation,
    CloudConfig,
    EmptyCloudError,
    backproject,
    bounded_downsample,
    project,
    remove_statistical_outliers,
    segmented_cloud,
    voxel_downsample,
)


def _tilted_camera() -> np.ndarray:
    yaw, pitch = 0.4, 0.15
    cz, sz, cy, sy = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    transform = top_down_camera(1.1)
    transform[:3, :3] = rz @ ry @ transform[:3, :3]
    transform[:3, 3] = [0.05, -0.03, 1.1]
    return transform


def test_a_pixel_round_trips_pixel_world_pixel():
    intrinsics = CameraIntrinsics(64, 48, 50.0, 52.0, 31.0, 24.5)
    transform = _tilted_camera()
    depth = np.random.default_rng(0).uniform(0.8, 1.2, (48, 64)).astype(np.float32)
    frame = RgbdFrame(np.zeros((48, 64, 3), np.uint8), depth, intrinsics, transform)
    world = backproject(frame)  # every pixel has a return: row-major, one point each
    uv, z = project(world, intrinsics, transform)
    u, v = np.meshgrid(np.arange(64), np.arange(48))
    np.testing.assert_allclose(uv[:, 0], u.reshape(-1), atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], v.reshape(-1), atol=1e-9)
    np.testing.assert_allclose(z, depth.reshape(-1), rtol=1e-6)


def test_a_known_world_point_projects_to_its_pixel_and_back():
    intrinsics = small_intrinsics()
    transform = top_down_camera(1.0)
    point = np.array([[0.1, 0.05, 0.0]])
    uv, z = project(point, intrinsics, transform)
    assert z[0] == pytest.approx(1.0)
    assert uv[0, 0] == pytest.approx(intrinsics.cx + intrinsics.fx * 0.1)
    assert uv[0, 1] == pytest.approx(intrinsics.cy - intrinsics.fy * 0.05)
    frame, _ = render(rectangle(0, 0, 0.3, 0.2), intrinsics=intrinsics)
    row, column = 100, 200
    pixel = np.zeros(frame.depth.shape, bool)
    pixel[row, column] = True
    world = backproject(frame, pixel)
    uv, _ = project(world, intrinsics, transform)
    np.testing.assert_allclose(uv[0], [column, row], atol=1e-6)
    assert world[0, 2] == pytest.approx(0.0, abs=1e-6)


def test_pixels_without_return_are_left_out():
    intrinsics = CameraIntrinsics(8, 6, 10.0, 10.0, 3.5, 2.5)
    depth = np.ones((6, 8), np.float32)
    depth[2, 3] = 0.0
    frame = RgbdFrame(np.zeros((6, 8, 3), np.uint8), depth, intrinsics, top_down_camera())
    assert len(backproject(frame)) == 6 * 8 - 1 and np.isfinite(backproject(frame)).all()
    mask = np.zeros((6, 8), bool)
    mask[2, 2:5] = True
    assert len(backproject(frame, mask)) == 2
    with pytest.raises(ValueError, match="shape"):
        backproject(frame, np.ones((3, 3), bool))


def test_voxel_downsample_averages_points_in_a_voxel():
    points = np.array([[0.001, 0.001, 0.0], [0.003, 0.003, 0.0], [0.012, 0.0, 0.0]])
    sampled = voxel_downsample(points, 0.01)
    np.testing.assert_allclose(sampled, [[0.002, 0.002, 0.0], [0.012, 0.0, 0.0]])


def test_bounded_downsample_respects_the_bound():
    points = np.random.default_rng(1).uniform(-0.2, 0.2, (20000, 3)) * [1, 1, 0.01]
    for bound in (50, 500, 3000):
        assert 0 < len(bounded_downsample(points, 0.002, bound)) <= bound


def test_statistical_outliers_are_removed():
    rng = np.random.default_rng(2)
    grid = np.stack(np.meshgrid(np.linspace(0, 0.2, 30), np.linspace(0, 0.2, 30)), -1)
    surface = np.column_stack([grid.reshape(-1, 2), np.zeros(900)])
    flying = rng.uniform([-0.1, -0.1, 0.1], [0.3, 0.3, 0.4], (10, 3))
    keep = remove_statistical_outliers(np.vstack([surface, flying]), neighbours=8, std_ratio=2.0)
    assert keep[:900].mean() > 0.99
    assert not keep[900:].any()


def test_centralisation_round_trips_and_keeps_heights():
    points = np.array([[1.0, 2.0, 0.01], [3.0, 4.0, 0.03]])
    centre = Centralisation.of(points)
    local = centre.to_local(points)
    np.testing.assert_allclose(local[:, :2].mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(local[:, 2], points[:, 2])
    np.testing.assert_allclose(centre.to_world(local), points)
    homogeneous = np.column_stack([local, np.ones(2)]) @ centre.world_from_local.T
    np.testing.assert_allclose(homogeneous[:, :3], points)


def test_segmented_cloud_of_a_raised_panel():
    footprint = rectangle(0.05, -0.02, 0.3, 0.2, yaw=0.3)
    frame, labels = render(footprint, bump(0.05, -0.02, 0.03, 0.04), noise_m=0.0005)
    cloud = segmented_cloud(frame, labels == 1, CloudConfig(max_points=2000))
    assert len(cloud.points) <= 2000
    np.testing.assert_allclose(cloud.points[:, :2].mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(cloud.centralisation.offset[:2], [0.05, -0.02], atol=0.005)
    assert cloud.points[:, 2].max() == pytest.approx(0.03, abs=0.003)
    np.testing.assert_allclose(cloud.world_points, cloud.points + cloud.centralisation.offset)


def test_an_empty_mask_is_a_clear_error():
    frame, labels = render(rectangle(0, 0, 0.3, 0.2))
    with pytest.raises(EmptyCloudError, match="fabric points"):
        segmented_cloud(frame, np.zeros_like(labels, dtype=bool))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"outlier_neighbours": -1},
        {"outlier_std_ratio": 0.0},
        {"voxel_size_m": 0.0},
        {"min_points": 10, "max_points": 5},
    ],
)
def test_cloud_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        CloudConfig(**kwargs)


def test_bounded_downsample_is_the_first_growing_voxel_grid_that_fits():
    points = np.random.default_rng(3).uniform(-0.2, 0.2, (20000, 3)) * [1, 1, 0.02]
    for bound in (40, 700, 5000):
        size = 0.002
        while len(voxel_downsample(points, size)) > bound:
            size *= 1.25
        np.testing.assert_array_equal(
            bounded_downsample(points, 0.002, bound), voxel_downsample(points, size)
        )
