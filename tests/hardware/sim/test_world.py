import dataclasses

import numpy as np
import pytest

from control.impedance import ImpedanceController
from hardware.interfaces import (
    ArmCommand,
    ArmState,
    DualArm,
    DualArmCommand,
    DualArmState,
    PanelGeometry,
    RgbdCamera,
    RgbdFrame,
)
from hardware.sim.camera import CameraConfig, CameraNoise, project
from hardware.sim.initial_states import InitialStateConfig
from hardware.sim.materials import MATERIAL_PRESETS
from hardware.sim.render import LABEL_FABRIC, LABEL_ROBOT
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.template import default_template

PRESS_TOWARDS_EACH_OTHER = DualArmCommand(
    ArmCommand(0.05, 0.0, 0.0, 4.0), ArmCommand(-0.05, 0.0, 0.0, 4.0)
)

PRESS_IN_PLACE = DualArmCommand(ArmCommand(fz=4.0), ArmCommand(fz=4.0))


@pytest.fixture(scope="module")
def panel():
    return default_template()


def _world(panel, **overrides):
    config = SimWorldConfig(**overrides)
    world = SimWorld(config, panel, (ImpedanceController(), ImpedanceController()))
    world.reset(panel.vertices)
    world.arms.connect()
    world.camera.connect()
    return world


def _run(world, command, steps):
    for _ in range(steps):
        world.arms.send(command)
        world.step()


def test_the_world_offers_the_hardware_interfaces_on_a_sim_clock(panel):
    world = _world(panel)
    assert isinstance(world.arms, DualArm) and isinstance(world.camera, RgbdCamera)
    assert world.time == 0.0
    state, frame = world.arms.read(), world.camera.read()
    assert isinstance(state, DualArmState) and isinstance(frame, RgbdFrame)
    assert frame.rgb.shape == (480, 640, 3) and frame.depth.shape == (480, 640)
    _run(world, PRESS_TOWARDS_EACH_OTHER, 40)  # the pads descend, then press and drag
    assert world.time == pytest.approx(40 * world.control_period_s) == pytest.approx(2.0)
    state, later = world.arms.read(), world.camera.read()
    assert state.left.timestamp == pytest.approx(2.0) and later.timestamp == pytest.approx(2.0)
    assert state.left.fz > 1.0 and state.right.fz > 1.0  # pressing
    assert state.left.position[0] > -0.2 + 0.01  # moved towards the right pad
    assert not np.array_equal(later.depth, frame.depth)


def test_interfaces_carry_no_simulator_only_fields(panel):
    world = _world(panel)
    frame, state = world.camera.read(), world.arms.read()
    names = {f.name for f in dataclasses.fields(frame)}
    assert names == {"rgb", "depth", "intrinsics", "camera_to_world", "timestamp"}
    assert {f.name for f in dataclasses.fields(state)} == {"left", "right"}
    arm_fields = {f.name for f in dataclasses.fields(state.left)}
    assert arm_fields == {"position", "orientation", "force", "torque", "timestamp"}
    assert type(frame) is RgbdFrame and type(state.left) is ArmState
    # ground truth is reached through the world only
    assert world.truth.labels().shape == frame.depth.shape
    assert world.truth.vertices().shape == panel.vertices.shape
    assert len(world.truth.contact()) == 2
    for device in (world.arms, world.camera):
        assert not any(hasattr(device, name) for name in ("truth", "labels", "vertices", "contact"))


def test_ground_truth_matches_what_the_camera_sees(panel):
    world = _world(panel, camera=CameraConfig(noise=CameraNoise.noiseless()))
    _run(world, PRESS_IN_PLACE, 40)
    frame, labels = world.camera.read(), world.truth.labels()
    vertices = world.truth.vertices()[~panel.is_boundary]  # a boundary pixel may miss the panel
    uv, depth = project(vertices, frame.intrinsics, frame.camera_to_world)
    u, v = np.round(uv).astype(int).T
    seen = labels[v, u]
    assert np.isin(seen, [LABEL_FABRIC, LABEL_ROBOT]).all()
    visible = seen == LABEL_FABRIC
    assert visible.mean() > 0.8
    half_thickness = world.config.material.thickness_m / 2  # the camera sees the upper surface
    np.testing.assert_allclose(
        frame.depth[v, u][visible], depth[visible] - half_thickness, atol=5e-5
    )
    np.testing.assert_array_equal(world.truth.fabric_mask(), labels == LABEL_FABRIC)
    np.testing.assert_array_equal(world.truth.depth(), frame.depth)  # noiseless camera
    poses = world.truth.pad_poses()
    pad_uv, _ = project(poses[:, :3], frame.intrinsics, frame.camera_to_world)
    pu, pv = np.round(pad_uv).astype(int).T
    assert (labels[pv, pu] == LABEL_ROBOT).all()
    assert all(c.pressing for c in world.truth.contact())


def test_frames_are_rendered_on_demand_and_deterministic(panel):
    first, second = _world(panel, seed=5), _world(panel, seed=5)
    for world in (first, second):
        _run(world, PRESS_TOWARDS_EACH_OTHER, 4)
    a, b = first.camera.read(), second.camera.read()
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(first.truth.vertices(), second.truth.vertices())
    again = first.camera.read()  # same sim time, same frame
    np.testing.assert_array_equal(again.depth, a.depth)
    other = _world(panel, seed=6)
    _run(other, PRESS_TOWARDS_EACH_OTHER, 4)
    assert not np.array_equal(other.camera.read().depth, a.depth)  # other noise


@dataclasses.dataclass(frozen=True)
class _BareGeometry:
    """A panel with nothing but the arrays of :class:`~hardware.interfaces.PanelGeometry`."""

    vertices: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    is_boundary: np.ndarray


def test_the_world_needs_no_more_of_a_panel_than_its_geometry(panel):
    bare = _BareGeometry(panel.vertices, panel.faces, panel.edges, panel.is_boundary)
    assert isinstance(bare, PanelGeometry) and isinstance(panel, PanelGeometry)
    worlds = _world(panel, seed=5), _world(bare, seed=5)
    for world in worlds:
        _run(world, PRESS_TOWARDS_EACH_OTHER, 4)
    np.testing.assert_array_equal(worlds[1].truth.vertices(), worlds[0].truth.vertices())
    np.testing.assert_array_equal(worlds[1].camera.read().depth, worlds[0].camera.read().depth)


def test_reset_restarts_the_clock_and_takes_a_random_wrinkled_state(panel):
    quick = InitialStateConfig(min_manipulations=1, max_manipulations=1, final_settle_s=0.3)
    world = _world(panel, initial_state=quick)
    _run(world, PRESS_TOWARDS_EACH_OTHER, 2)
    start = world.reset(seed=3, position=(0.05, -0.02), neckline_deg=90.0)
    assert world.time == 0.0
    np.testing.assert_array_equal(world.truth.vertices(), start)
    np.testing.assert_allclose(start[:, :2].mean(axis=0), [0.05, -0.02], atol=0.02)
    assert start[:, 2].max() > 0.005  # wrinkled
    np.testing.assert_array_equal(
        world.reset(seed=3, position=(0.05, -0.02), neckline_deg=90.0), start
    )


def test_config_validation_names_the_broken_constraint():
    with pytest.raises(ValueError, match="whole ticks"):
        SimWorldConfig(control_rate_hz=30.0)
    with pytest.raises(ValueError, match="arm bases"):
        SimWorldConfig(arm_bases=((-0.5, -0.7, 0.2), (0.5, -0.7, 0.55)))
    with pytest.raises(ValueError, match="table_size"):
        SimWorldConfig(table_size=(1.0, 0.0))
    assert SimWorldConfig(material="default").material == MATERIAL_PRESETS["default"]
