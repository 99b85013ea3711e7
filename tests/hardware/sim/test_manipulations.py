import numpy as np
import pytest

from app.synthetic_data import GenerateDataConfig
from control.impedance import ImpedanceController
from hardware.sim.manipulations import (
    ManipulationError,
    PadDragConfig,
    TwoHandLiftConfig,
    drag_with_pads,
    lift_two_patches,
    pad_resting_height,
    random_pad_poses,
)
from hardware.sim.world import SimWorld
from perception.template import default_template

PHYSICS = GenerateDataConfig.test_size().world.physics
"""Coarse physics on a 60-vertex panel, as in the data generator's test size."""


@pytest.fixture(scope="module")
def panel():
    return default_template(n_vertices=60)


def _world(panel) -> SimWorld:
    """The data generator's cheap test-size world (coarse physics, small frames)."""
    config = GenerateDataConfig.test_size().world
    return SimWorld(config, panel, (ImpedanceController(), ImpedanceController()))


@pytest.mark.parametrize("release", [0.0, 1.0])
def test_pad_drags_move_the_fabric_and_end_pressing_or_lifted(panel, release):
    world = _world(panel)
    start = world.reset(seed=3)
    world.arms.connect()
    drag = PadDragConfig(
        drag_s=(0.5, 0.5),
        press_s=0.8,  # a pad placed over a tall wrinkle starts up to 5 cm high and must land
        release_s=0.1,
        release_probability=release,
        speed_m_s=(0.08, 0.08),
    )
    drag_with_pads(world, start, 2, drag, np.random.default_rng(0))
    pressing = [contact.pressing for contact in world.truth.contact()]
    assert pressing == ([False, False] if release else [True, True])
    moved = np.linalg.norm(world.truth.vertices() - start, axis=1)
    assert moved.max() > 0.02
    if release:
        assert np.all(world.truth.pad_poses()[:, 2] > 0.01)


def test_two_hand_lift_raises_and_moves_two_patches(panel):
    world = _world(panel)
    start = world.reset(seed=3)
    lift = TwoHandLiftConfig(move_m=(0.08, 0.08), settle_s=0.0)
    final = lift_two_patches(world, start, lift, np.random.default_rng(1))
    moved = np.linalg.norm(final - start, axis=1)
    assert moved.max() > 0.05
    assert final[:, 2].max() > start[:, 2].max()
    assert len(world.truth.physics.pinned) == 0


def test_a_second_patch_or_pad_out_of_reach_is_a_manipulation_error(panel):
    world = _world(panel)
    flat = panel.vertices.copy()
    far = (10.0, 11.0)
    with pytest.raises(ManipulationError, match="second patch"):
        lift_two_patches(world, flat, TwoHandLiftConfig(gap_m=far), np.random.default_rng(0))
    world.arms.connect()
    with pytest.raises(ManipulationError, match="second grasp point"):
        drag_with_pads(world, flat, 2, PadDragConfig(pad_distance_m=far), np.random.default_rng(0))


def test_pads_rest_on_the_fabric_top_or_hover_or_wait_at_home(panel):
    world = _world(panel)
    thickness = world.config.material.thickness_m
    raised = panel.vertices + [0.0, 0.0, 0.01]
    assert pad_resting_height(world, raised, raised[0]) == pytest.approx(0.01 + thickness)
    assert pad_resting_height(world, raised, np.array([5.0, 5.0, 0.0])) == thickness
    rng = np.random.default_rng(0)
    home = random_pad_poses(world, raised, rng, over_fabric=0.0, pressing=1.0)
    np.testing.assert_array_equal(home[:, :2], PHYSICS.home_positions)
    np.testing.assert_array_equal(home[:, 2], PHYSICS.hover_height_m)
    resting = random_pad_poses(world, raised, rng, over_fabric=1.0, pressing=1.0)
    interior = raised[~panel.is_boundary]
    for pose in resting:
        assert np.min(np.linalg.norm(interior[:, :2] - pose[:2], axis=1)) == 0.0
        assert pose[2] == pytest.approx(pad_resting_height(world, raised, pose[:3]))
    hovering = random_pad_poses(world, raised, rng, over_fabric=1.0, pressing=0.0)
    assert np.all(hovering[:, 2] >= PHYSICS.hover_height_m)


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: PadDragConfig(release_probability=2.0), "release_probability"),
        (lambda: PadDragConfig(speed_m_s=(0.1, 0.01)), "speed_m_s"),
        (lambda: PadDragConfig(press_s=0.0), "press_s"),
        (lambda: TwoHandLiftConfig(lift_m=(0.0, 0.1)), "lift_m"),
        (lambda: TwoHandLiftConfig(settle_s=-1.0), "settle_s"),
    ],
)
def test_configs_reject_bad_values(build, message):
    with pytest.raises(ValueError, match=message):
        build()
