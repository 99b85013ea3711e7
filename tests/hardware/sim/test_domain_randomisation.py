import dataclasses

import numpy as np
import pytest

from hardware.sim import shapes
from hardware.sim.camera import CameraConfig, CameraNoise, SimCamera, StaticScene, deproject
from hardware.sim.randomisation import DomainRandomisation
from hardware.sim.render import LABEL_FABRIC, LABEL_ROBOT
from perception.template import default_template

FABRIC_Z = 0.0002
SMALL = CameraConfig(width=320, height=240)
NO_POSE_JITTER = DomainRandomisation(position_jitter_mm=0.0, rotation_jitter_deg=0.0)


@pytest.fixture(scope="module")
def scene():
    panel = default_template()
    vertices = panel.vertices.copy()
    vertices[:, 2] = FABRIC_Z
    meshes = [shapes.fabric(vertices, panel.faces, panel.vertices[:, :2])]
    for x, base in ((-0.1, (-0.6, -0.3, 0.5)), (0.12, (0.6, -0.3, 0.5))):
        bottom = np.array([x, 0.0, 2 * FABRIC_Z])
        meshes.append(shapes.pad(bottom, 0.0, 0.025, 0.03))
        meshes += shapes.arm_links(
            bottom + [0.0, 0.0, 0.03], np.array(base), shapes.ArmLinkGeometry()
        )
    meshes.append(shapes.table((1.6, 1.2)))
    return tuple(meshes)


def _camera(scene, config=SMALL, seed=0, time=0.0):
    camera = SimCamera(config, StaticScene(scene, time=time), seed=seed)
    camera.connect()
    return camera


def _randomised(randomisation=None, noise=None):
    config = dataclasses.replace(SMALL, randomisation=randomisation or DomainRandomisation())
    return config if noise is None else dataclasses.replace(config, noise=noise)


def test_no_randomisation_gives_the_default_frames_bit_identically(scene):
    default = _camera(scene).read()
    explicit = _camera(scene, dataclasses.replace(SMALL, randomisation=None)).read()
    assert explicit.rgb.tobytes() == default.rgb.tobytes()
    assert explicit.depth.tobytes() == default.depth.tobytes()
    np.testing.assert_array_equal(explicit.camera_to_world, SMALL.camera_to_world)


def test_randomised_frames_differ_from_the_default_and_between_seeds_and_repeat_per_seed(scene):
    default = _camera(scene).read()
    first, again = (_camera(scene, _randomised(), seed=1).read() for _ in range(2))
    other = _camera(scene, _randomised(), seed=2).read()
    later = _camera(scene, _randomised(), seed=1, time=0.05).read()
    assert not np.array_equal(first.rgb, default.rgb)
    assert not np.array_equal(first.rgb, other.rgb)
    assert not np.array_equal(first.rgb, later.rgb)  # every frame draws anew
    assert first.rgb.tobytes() == again.rgb.tobytes()
    assert first.depth.tobytes() == again.depth.tobytes()
    np.testing.assert_array_equal(first.camera_to_world, again.camera_to_world)


def test_appearance_alone_changes_neither_depth_nor_labels(scene):
    default = _camera(scene).render()
    for seed in range(3):
        randomised = _camera(scene, _randomised(NO_POSE_JITTER), seed=seed)
        clean = randomised.render()
        np.testing.assert_array_equal(clean.depth, default.depth)
        np.testing.assert_array_equal(clean.labels, default.labels)
        assert not np.array_equal(clean.rgb, default.rgb)
        np.testing.assert_array_equal(randomised.read().camera_to_world, SMALL.camera_to_world)


def test_pose_jitter_is_the_true_pose_of_the_frame(scene):
    jitter = DomainRandomisation(position_jitter_mm=10.0, rotation_jitter_deg=1.0)
    camera = _camera(scene, _randomised(jitter, CameraNoise.noiseless()), seed=3)
    frame = camera.read()
    nominal = SMALL.camera_to_world
    moved = np.linalg.norm(frame.camera_to_world[:3, 3] - nominal[:3, 3])
    assert 0.0 < moved <= np.sqrt(3) * 0.010
    turn = frame.camera_to_world[:3, :3].T @ nominal[:3, :3]
    assert 0.0 < np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1))) <= np.sqrt(3)
    np.testing.assert_array_equal(camera.camera_to_world, frame.camera_to_world)
    labels = camera.render().labels
    v, u = np.nonzero(labels == LABEL_FABRIC)
    points = deproject(u, v, frame.depth[v, u], frame.intrinsics, frame.camera_to_world)
    np.testing.assert_allclose(points[:, 2], FABRIC_Z, atol=1e-5)  # the fabric stays where it is
    assert (labels == LABEL_ROBOT).any()
    default = _camera(scene).render()
    assert abs(
        int((labels == LABEL_FABRIC).sum()) - int((default.labels == LABEL_FABRIC).sum())
    ) < (0.05 * (default.labels == LABEL_FABRIC).sum())


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("table_rgb_jitter", -1),
        ("fabric_rgb_jitter", 300),
        ("robot_rgb_jitter", 2.5),
        ("table_texture_contrast", 1.0),
        ("table_texture_cell_m", 0.0),
        ("fabric_print_probability", 1.5),
        ("fabric_print_period_m", (0.05, 0.01)),
        ("fabric_print_period_m", (0.0, 0.01)),
        ("ambient", (0.2, 1.5)),
        ("ambient", 0.3),
        ("light_gain", (0.0, 1.0)),
        ("light_tilt_deg", 90.0),
        ("position_jitter_mm", -1.0),
        ("rotation_jitter_deg", float("nan")),
    ],
)
def test_invalid_ranges_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"^{field} must"):
        DomainRandomisation(**{field: value})
