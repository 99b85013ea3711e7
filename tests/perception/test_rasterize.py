import numpy as np
import pytest
import shapely
from perception_fixtures import bump, rectangle, render
from shapely import contains_xy

from perception.pointcloud import CloudConfig, segmented_cloud
from perception.rasterize import RasterConfig, height_map, image_to_points, rasterize_points


def _footprint_iou(image, polygon, config):
    centres = config.pixel_centres()
    expected = contains_xy(polygon, centres[..., 0], centres[..., 1])
    occupied = image > 0
    return (expected & occupied).sum() / (expected | occupied).sum()


def test_pixel_geometry_puts_plus_y_up_and_plus_x_right():
    config = RasterConfig(resolution=8, extent_m=0.8, fill_radius_m=0.0)
    image = rasterize_points(np.array([[0.35, 0.35, 0.0], [-0.35, -0.35, 0.05]]), config)
    assert image[0, 7] == pytest.approx(config.floor)
    assert image[7, 0] == pytest.approx(config.floor + (1 - config.floor) * 0.5)
    assert np.count_nonzero(image) == 2
    np.testing.assert_allclose(config.pixel_centres()[0, 7], [0.35, 0.35])


def test_normalisation_round_trips_and_saturates():
    config = RasterConfig(max_height_m=0.08, floor=0.25)
    heights = np.array([0.0, 0.02, 0.08])
    np.testing.assert_allclose(config.decode(config.encode(heights)), heights)
    assert config.encode(np.array([0.5]))[0] == 1.0
    assert config.encode(np.array([-0.01]))[0] == 0.25


def test_highest_point_wins_a_pixel():
    config = RasterConfig(resolution=8, fill_radius_m=0.0)
    heights = height_map(np.array([[0.01, 0.01, 0.02], [0.011, 0.012, 0.05]]), config)
    assert np.nanmax(heights) == pytest.approx(0.05)
    assert np.isfinite(heights).sum() == 1


@pytest.mark.parametrize("resolution", [128, 256])
def test_a_flat_panel_gives_its_footprint_at_constant_height(resolution):
    """Through the real pipeline: render, mask, cloud, rasterise."""
    footprint = rectangle(0.04, -0.03, 0.4, 0.25, yaw=0.5)
    frame, labels = render(footprint)
    cloud = segmented_cloud(frame, labels == 1, CloudConfig(max_points=6000))
    config = RasterConfig(resolution=resolution)
    image = rasterize_points(cloud.points, config)
    local = shapely.Polygon(footprint - cloud.centralisation.offset[:2])
    assert _footprint_iou(image, local, config) >= 0.95
    occupied = image[image > 0]
    np.testing.assert_allclose(occupied, config.floor, atol=(1 - config.floor) * 0.002 / 0.1)


def test_filling_closes_gaps_without_growing_the_outline():
    config = RasterConfig(resolution=128, extent_m=0.8, fill_radius_m=0.015)
    side = np.arange(-0.1, 0.1001, 0.012)
    xx, yy = np.meshgrid(side, side)
    sparse = np.column_stack([xx.reshape(-1), yy.reshape(-1), np.full(xx.size, 0.01)])
    image = rasterize_points(sparse, config)
    square = shapely.box(-0.1, -0.1, 0.1, 0.1)
    assert _footprint_iou(image, square, config) >= 0.9
    unfilled = rasterize_points(sparse, RasterConfig(resolution=128, fill_radius_m=0.0))
    assert np.count_nonzero(unfilled) < 0.5 * np.count_nonzero(image)
    np.testing.assert_allclose(image[image > 0], config.encode(np.array([0.01]))[0], rtol=1e-6)


def test_a_raised_patch_reads_higher_than_the_flat_part():
    footprint = rectangle(0.0, 0.0, 0.35, 0.3)
    frame, labels = render(footprint, bump(0.05, 0.05, 0.04, 0.03))
    cloud = segmented_cloud(frame, labels == 1)
    config = RasterConfig()
    image = rasterize_points(cloud.points, config)
    peak = config.decode(image.max())
    assert peak == pytest.approx(0.04, abs=0.004)
    row, column = config.to_pixels(np.array([[0.05, 0.05]]) - cloud.centralisation.offset[:2])
    assert config.decode(image[row[0], column[0]]) == pytest.approx(0.04, abs=0.005)


def test_image_to_points_inverts_rasterisation():
    config = RasterConfig(resolution=64, fill_radius_m=0.0)
    points = np.array([[0.0625, 0.0625, 0.02], [-0.1, 0.2, 0.0]])
    image = rasterize_points(points, config)
    back = image_to_points(image, config)
    assert len(back) == 2
    for point in points:
        nearest = back[np.argmin(np.linalg.norm(back[:, :2] - point[:2], axis=1))]
        assert np.abs(nearest[:2] - point[:2]).max() <= config.pixel_size_m / 2 + 1e-12
        assert nearest[2] == pytest.approx(point[2], abs=1e-6)
    with pytest.raises(ValueError, match="64x64"):
        image_to_points(np.zeros((32, 32)), config)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"resolution": 4},
        {"extent_m": 0.0},
        {"max_height_m": -1.0},
        {"floor": 0.0},
        {"floor": 1.0},
        {"fill_radius_m": -0.1},
    ],
)
def test_raster_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        RasterConfig(**kwargs)
