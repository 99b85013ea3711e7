import dataclasses

import numpy as np
import pytest

from hardware.interfaces import RgbdCamera
from hardware.sim import shapes
from hardware.sim.camera import (
    CameraConfig,
    CameraNoise,
    SimCamera,
    StaticScene,
    deproject,
    project,
)
from hardware.sim.render import LABEL_FABRIC, LABEL_ROBOT
from perception.template import default_template

FABRIC_Z = 0.0002
PAD_RADIUS = 0.025
PAD_HEIGHT = 0.03
PAD_CENTRES = np.array([[-0.1, 0.05], [0.12, -0.08]])
NOISELESS = CameraConfig(noise=CameraNoise.noiseless())


@pytest.fixture(scope="module")
def panel():
    return default_template()


def _fabric(panel):
    vertices = panel.vertices.copy()
    vertices[:, 2] = FABRIC_Z
    return shapes.fabric(vertices, panel.faces, panel.vertices[:, :2])


def _pads_and_arms():
    meshes = []
    for (x, y), base in zip(PAD_CENTRES, [(-0.6, -0.3, 0.5), (0.6, -0.3, 0.5)], strict=True):
        bottom = np.array([x, y, 2 * FABRIC_Z])
        meshes.append(shapes.pad(bottom, 0.0, PAD_RADIUS, PAD_HEIGHT))
        top = bottom + [0.0, 0.0, PAD_HEIGHT]
        meshes += shapes.arm_links(top, np.array(base), shapes.ArmLinkGeometry())
    return meshes


def _camera(meshes, config=NOISELESS, time=0.0, seed=0):
    camera = SimCamera(config, StaticScene(tuple(meshes), time=time), seed=seed)
    camera.connect()
    return camera


def _pixels(camera, points_xy, z):
    points = np.column_stack([points_xy, np.full(len(points_xy), z)])
    uv, _ = camera.project(points)
    return np.round(uv).astype(int)


def test_default_camera_is_l515_like_and_looks_straight_down():
    config = CameraConfig()
    k = config.intrinsics
    assert (k.width, k.height) == (640, 480)
    assert np.degrees(2 * np.arctan(k.width / 2 / k.fx)) == pytest.approx(70.0)
    assert np.degrees(2 * np.arctan(k.height / 2 / k.fy)) == pytest.approx(55.0)
    pose = config.camera_to_world
    np.testing.assert_allclose(pose[:3, 3], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(pose[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)  # optical axis down
    np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)


def test_bare_table_depth_equals_the_analytic_plane_depth():
    camera = _camera([shapes.table((2.0, 1.6))])
    frame = camera.read()
    assert frame.depth.dtype == np.float32 and frame.rgb.dtype == np.uint8
    np.testing.assert_allclose(frame.depth, 1.0, rtol=0, atol=1e-6)

    tilted = dataclasses.replace(NOISELESS, position=(0.1, -0.3, 0.9), target=(0.0, 0.05, 0.0))
    camera = _camera([shapes.table((3.0, 3.0))], tilted)
    frame = camera.read()
    v, u = np.mgrid[0:480, 0:640]
    rays = camera.deproject(u, v, np.ones(u.shape)) - tilted.position  # points at depth 1
    expected = tilted.position[2] / -rays[..., 2]  # where each ray meets z = 0
    np.testing.assert_allclose(frame.depth, expected, rtol=1e-6)


def test_pads_occlude_the_fabric_in_depth_and_mask(panel):
    table = shapes.table((2.0, 1.6))
    fabric_only = _camera([_fabric(panel), table])
    with_pads = _camera([*_pads_and_arms(), _fabric(panel), table])
    disc = PAD_CENTRES[:, None, :] + 0.8 * PAD_RADIUS * np.stack(
        [np.cos(np.linspace(0, 2 * np.pi, 12)), np.sin(np.linspace(0, 2 * np.pi, 12))], -1
    )
    under_pads = _pixels(with_pads, np.concatenate([PAD_CENTRES, disc.reshape(-1, 2)]), FABRIC_Z)
    u, v = under_pads[:, 0], under_pads[:, 1]

    before, after = fabric_only.render(), with_pads.render()
    assert (before.labels[v, u] == LABEL_FABRIC).all()
    np.testing.assert_allclose(before.depth[v, u], 1.0 - FABRIC_Z, atol=1e-6)
    assert (after.labels[v, u] == LABEL_ROBOT).all()
    pad_top_depth = 1.0 - 2 * FABRIC_Z - PAD_HEIGHT  # the wrist, nearer still, covers its centre
    assert (after.depth[v, u] <= pad_top_depth + 1e-6).all()
    seen = with_pads.read().depth[v, u]
    assert (seen[seen > 0] <= pad_top_depth + 1e-6).all()
    # every fabric pixel outside the robot is still fabric, and nothing else changed
    robot = after.labels == LABEL_ROBOT
    assert (after.labels[~robot] == before.labels[~robot]).all()
    np.testing.assert_array_equal(after.depth[~robot], before.depth[~robot])
    assert (before.labels[robot] == LABEL_FABRIC).sum() > 500  # the arms hide some fabric too


def test_project_and_deproject_round_trip():
    camera = SimCamera(CameraConfig(position=(0.05, -0.1, 1.1)), StaticScene(()))
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.4, -0.3, 0.0], [0.4, 0.3, 0.3], (50, 3))
    uv, depth = camera.project(points)
    np.testing.assert_allclose(camera.deproject(uv[:, 0], uv[:, 1], depth), points, atol=1e-12)
    pixels = rng.uniform([0, 0], [639, 479], (50, 2))
    depths = rng.uniform(0.5, 1.2, 50)
    world = deproject(pixels[:, 0], pixels[:, 1], depths, camera.intrinsics, camera.camera_to_world)
    uv, depth = project(world, camera.intrinsics, camera.camera_to_world)
    np.testing.assert_allclose(uv, pixels, atol=1e-9)
    np.testing.assert_allclose(depth, depths, atol=1e-12)


def test_a_world_point_renders_at_its_projected_pixel():
    config = dataclasses.replace(NOISELESS, position=(0.2, -0.3, 0.9))
    table = shapes.table((3.0, 3.0))
    for point in ([0.1, 0.05, 0.0], [-0.25, 0.15, 0.0], [0.3, -0.2, 0.0]):
        marker = shapes.box(np.array(point) + [0, 0, 0.002], (0.003, 0.003, 0.002))
        camera = _camera([marker, table], config)
        top = np.array(point) + [0.0, 0.0, 0.004]
        (u, v), _ = (a[0] for a in camera.project(top))
        result = camera.render()
        pixel = round(v), round(u)
        assert result.labels[pixel] == LABEL_ROBOT
        seen = camera.deproject(pixel[1], pixel[0], result.depth[pixel])  # on the marker's top
        assert seen[2] == pytest.approx(top[2], abs=1e-5)
        np.testing.assert_allclose(seen[:2], top[:2], atol=0.003)
        hit = np.argwhere(result.labels == LABEL_ROBOT)
        np.testing.assert_allclose(hit.mean(axis=0), [v, u], atol=1.0)


def test_noise_is_seeded_and_a_function_of_sim_time(panel):
    meshes = [*_pads_and_arms(), _fabric(panel), shapes.table((2.0, 1.6))]
    config = CameraConfig()
    first = _camera(meshes, config, time=1.25, seed=3).read()
    again = _camera(meshes, config, time=1.25, seed=3)
    for frame in (again.read(), again.read()):
        np.testing.assert_array_equal(frame.depth, first.depth)
        np.testing.assert_array_equal(frame.rgb, first.rgb)
    later = _camera(meshes, config, time=1.30, seed=3).read()
    other_seed = _camera(meshes, config, time=1.25, seed=4).read()
    assert not np.array_equal(later.depth, first.depth)
    assert not np.array_equal(other_seed.depth, first.depth)
    assert first.timestamp == 1.25 and later.timestamp == 1.30


def test_noise_statistics_match_the_model():
    noise = CameraNoise(
        depth_std=0.002, depth_quantum=0.0, missing=0.05, edge_dropout=0.5, rgb_std=3.0
    )
    block = shapes.box(np.array([0.0, 0.0, 0.05]), (0.1, 0.1, 0.05))
    camera = _camera([block, shapes.table((2.0, 1.6))], CameraConfig(noise=noise), time=0.4)
    clean, frame = camera.render(), camera.read()
    valid = frame.depth > 0
    residual = (frame.depth - clean.depth)[valid]
    assert residual.std() == pytest.approx(0.002, rel=0.05)
    assert abs(residual.mean()) < 2e-4
    # block outline: a depth jump of 0.1 m; away from it only random missing returns
    jump = np.zeros(clean.depth.shape, bool)
    jump[:, 1:] |= np.abs(np.diff(clean.depth, axis=1)) > noise.edge_threshold
    jump[:, :-1] |= np.abs(np.diff(clean.depth, axis=1)) > noise.edge_threshold
    jump[1:] |= np.abs(np.diff(clean.depth, axis=0)) > noise.edge_threshold
    jump[:-1] |= np.abs(np.diff(clean.depth, axis=0)) > noise.edge_threshold
    assert (~valid[~jump]).mean() == pytest.approx(0.05, abs=0.005)
    assert (~valid[jump]).mean() == pytest.approx(1 - 0.95 * 0.5, abs=0.05)
    colour = frame.rgb.astype(float) - clean.rgb
    assert colour.std() == pytest.approx(3.0, rel=0.05)


def test_depth_is_quantised_and_limited_to_the_working_range():
    table = shapes.table((2.0, 1.6))
    quantised = CameraNoise(depth_std=0.003, depth_quantum=0.001, missing=0.0, edge_dropout=0.0)
    depth = _camera([table], CameraConfig(noise=quantised)).read().depth.astype(float)
    np.testing.assert_allclose(depth / 0.001, np.round(depth / 0.001), atol=1e-3)
    too_near = dataclasses.replace(quantised, min_range=1.2, max_range=5.0)
    assert (_camera([table], CameraConfig(noise=too_near)).read().depth == 0).all()


def test_the_camera_is_an_rgbd_camera_that_must_be_connected():
    camera = SimCamera(NOISELESS, StaticScene((shapes.table((2.0, 1.6)),)))
    assert isinstance(camera, RgbdCamera)
    assert not camera.is_connected()
    with pytest.raises(RuntimeError, match="connect"):
        camera.read()
    with camera:
        assert camera.is_connected()
        frame = camera.read()
    assert not camera.is_connected()
    np.testing.assert_array_equal(frame.camera_to_world, NOISELESS.camera_to_world)
    assert frame.intrinsics == NOISELESS.intrinsics
    field_names = {f.name for f in dataclasses.fields(frame)}
    assert field_names == {"rgb", "depth", "intrinsics", "camera_to_world", "timestamp"}


def test_config_validation_names_the_broken_constraint():
    with pytest.raises(ValueError, match="missing"):
        CameraNoise(missing=1.5)
    with pytest.raises(ValueError, match="max_range"):
        CameraNoise(min_range=2.0, max_range=1.0)
    with pytest.raises(ValueError, match="parallel"):
        CameraConfig(up=(0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="field of view"):
        CameraConfig(fov_x_deg=180.0)
    with pytest.raises(ValueError, match="position"):
        CameraConfig(position=(0.0, 1.0))
