"""The flat template registered to the fabric's silhouette (perception/planar_registration.py)."""

import numpy as np
import pytest
from perception_fixtures import Pad, bump, render

from control.impedance import ImpedanceController
from hardware.interfaces import ArmState, CameraIntrinsics
from hardware.sim.camera import CameraConfig, SimCamera
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.metrics import target_mesh
from perception.panel_outline import Outline
from perception.planar_registration import (
    PlanarPose,
    PlanarRegistration,
    PlanarRegistrationConfig,
    rigid_pose_of,
)
from perception.segmentation import GeometricSegmenter, GeometricSegmenterConfig
from perception.template import TemplateMesh

VGA = CameraIntrinsics.from_fov(640, 480, 70.0, 55.0)
L_SHAPE = np.array([[0.0, 0.0], [0.36, 0.0], [0.36, 0.14], [0.15, 0.14], [0.15, 0.3], [0.0, 0.3]])


@pytest.fixture(scope="module")
def l_panel():
    """A panel no fixture of the estimator was made for: an L-shaped outline."""
    return TemplateMesh.from_outline(Outline(L_SHAPE, source="l_panel"), n_vertices=200)


@pytest.fixture(scope="module")
def world(template):
    world = SimWorld(SimWorldConfig(), template, (ImpedanceController(), ImpedanceController()))
    world.arms.connect()
    return world


def _sim_view(world, segmenter):
    arms = world.arms.read()
    with SimCamera(CameraConfig(), world.scene, seed=3) as camera:
        frame = camera.read()
    mask = segmenter.segment(frame, [arms.left, arms.right])
    return frame, mask, [arms.left, arms.right]


def _segmenter(pad_radius_m: float = 0.04) -> GeometricSegmenter:
    return GeometricSegmenter(GeometricSegmenterConfig().with_round_pads(pad_radius_m))


def _rendered(panel, pose: PlanarPose, footprint=None, height=None, pads=()):
    """A rendered frame of ``panel`` lying at ``pose`` (or of another ``footprint``)."""
    outline = pose.apply(panel.outline) if footprint is None else footprint
    frame, _ = render(outline, height=height, pads=pads, intrinsics=VGA)
    return frame, _segmenter(0.035).segment(frame)


def _start(registration, pose: PlanarPose, dx=0.012, dy=-0.008, dyaw_deg=3.0) -> np.ndarray:
    """The flat template a little away from ``pose``: where the network's mesh might put it."""
    off = PlanarPose(pose.x + dx, pose.y + dy, pose.yaw + np.radians(dyaw_deg))
    return registration.flat_vertices(off)


def _pose_error(found: PlanarPose, true: PlanarPose) -> tuple[float, float]:
    turn = np.degrees(abs(np.angle(np.exp(1j * (found.yaw - true.yaw)))))
    return float(np.hypot(found.x - true.x, found.y - true.y)), float(turn)


@pytest.mark.parametrize("pose", [PlanarPose(0.04, -0.03, 2.4), PlanarPose(-0.06, 0.02, -0.5)])
def test_a_flat_panel_in_the_simulator_is_registered_to_a_fraction_of_a_millimetre(
    world, template, pose
):
    world.reset(target_mesh(template, pose.x, pose.y, pose.yaw))
    frame, mask, arms = _sim_view(world, _segmenter(world.config.physics.pad_radius_m))
    registration = PlanarRegistration(template, pad_radius_m=world.config.physics.pad_radius_m)
    result = registration.register(frame, mask, _start(registration, pose), arms)
    assert result.accepted, result.reason
    shift, turn = _pose_error(result.pose, pose)
    assert shift < 0.0005 and turn < 0.1
    placed = registration.flat_vertices(result.pose)
    assert np.linalg.norm(placed - world.truth.vertices(), axis=1).mean() < 0.001


def test_a_panel_of_another_outline_is_registered_with_a_pad_hiding_part_of_its_edge(l_panel):
    pose = PlanarPose(0.02, 0.03, 0.7)
    edge = pose.apply(l_panel.outline[:1])[0]  # a corner, half under a hovering pad
    frame, mask = _rendered(l_panel, pose, pads=[Pad(edge[0], edge[1], top=0.08)])
    registration = PlanarRegistration(l_panel)
    # no arms given: the hidden outline is found from the depth in front of the table
    result = registration.register(frame, mask, _start(registration, pose), [])
    assert result.accepted, result.reason
    shift, turn = _pose_error(result.pose, pose)
    assert shift < 0.001 and turn < 0.1


def test_a_wrinkled_panel_is_refused(world, template):
    world.reset(seed=0)
    frame, mask, arms = _sim_view(world, _segmenter(world.config.physics.pad_radius_m))
    registration = PlanarRegistration(template, pad_radius_m=world.config.physics.pad_radius_m)
    start = registration.flat_vertices(
        rigid_pose_of(world.truth.vertices()[:, :2], template.vertices[:, :2])
    )
    result = registration.register(frame, mask, start, arms)
    assert not result.accepted
    assert result.coverage < registration.config.min_coverage or result.raised > 0.005


def test_a_ridge_inside_the_panel_is_refused_while_the_outline_fits(l_panel):
    pose = PlanarPose(0.0, 0.0, 0.3)
    ridge = bump(*pose.apply(np.array([[-0.07, -0.05]]))[0], amplitude=0.02, width=0.02)
    frame, mask = _rendered(l_panel, pose, height=ridge)
    start = PlanarRegistration(l_panel).flat_vertices(pose)
    refused = PlanarRegistration(l_panel).register(frame, mask, start, [])
    assert not refused.accepted and "raised" in refused.reason
    assert refused.coverage > 0.99
    lenient = PlanarRegistration(l_panel, PlanarRegistrationConfig(max_raised=refused.raised))
    assert lenient.register(frame, mask, start, []).accepted


def test_missing_fabric_crosses_min_coverage_both_ways(l_panel):
    pose = PlanarPose(0.0, 0.0, 0.0)
    cut = l_panel.outline.copy()
    cut[np.isclose(cut[:, 0], cut[:, 0].max()), 0] -= 0.02  # the foot's end 2 cm short
    frame, mask = _rendered(l_panel, pose, footprint=cut)
    start = PlanarRegistration(l_panel).flat_vertices(pose)
    coverage = PlanarRegistration(l_panel).register(frame, mask, start, []).coverage
    assert 0.5 < coverage < 0.99
    for threshold, accepted in [(coverage - 0.01, True), (coverage + 0.01, False)]:
        registration = PlanarRegistration(l_panel, PlanarRegistrationConfig(min_coverage=threshold))
        result = registration.register(frame, mask, start, [])
        assert result.accepted is accepted, result.reason
        assert accepted or "outline covered" in result.reason


def test_fabric_beyond_the_outline_crosses_min_containment_both_ways(l_panel):
    pose = PlanarPose(0.0, 0.0, 0.0)
    grown = l_panel.outline.copy()
    grown[np.isclose(grown[:, 0], grown[:, 0].max()), 0] += 0.02  # other fabric beyond the foot
    frame, mask = _rendered(l_panel, pose, footprint=grown)
    start = PlanarRegistration(l_panel).flat_vertices(pose)
    containment = PlanarRegistration(l_panel).register(frame, mask, start, []).containment
    assert 0.5 < containment < 0.99
    for threshold, accepted in [(containment - 0.01, True), (containment + 0.01, False)]:
        config = PlanarRegistrationConfig(min_containment=threshold, min_coverage=0.5)
        result = PlanarRegistration(l_panel, config).register(frame, mask, start, [])
        assert result.accepted is accepted, result.reason


def test_a_start_too_far_from_the_fit_is_refused(l_panel):
    pose = PlanarPose(0.0, 0.0, 0.0)
    frame, mask = _rendered(l_panel, pose)
    registration = PlanarRegistration(l_panel, PlanarRegistrationConfig(max_shift_m=0.005))
    far = _start(registration, pose, dx=0.008, dy=0.0, dyaw_deg=0.0)
    near = _start(registration, pose, dx=0.003, dy=0.0, dyaw_deg=0.0)
    assert "max_shift_m" in registration.register(frame, mask, far, []).reason
    assert registration.register(frame, mask, near, []).accepted


def test_rigid_pose_of_recovers_a_pose():
    points = np.random.default_rng(0).normal(size=(50, 2))
    pose = PlanarPose(0.3, -0.2, 2.9)
    found = rigid_pose_of(pose.apply(points), points)
    np.testing.assert_allclose([found.x, found.y, found.yaw], [pose.x, pose.y, pose.yaw])
    np.testing.assert_allclose(found.inverse_apply(pose.apply(points)), points, atol=1e-12)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("cell_m", 0.0),
        ("truncation_m", -1.0),
        ("tolerance_m", float("nan")),
        ("min_coverage", 1.5),
        ("max_raised", -0.1),
        ("iterations", 0),
        ("max_turn_deg", -1.0),
    ],
)
def test_invalid_settings_are_refused_by_name(name, value):
    with pytest.raises(ValueError, match=name):
        PlanarRegistrationConfig(**{name: value})


def test_the_outline_under_an_arms_pad_is_left_out(l_panel):
    pose = PlanarPose(0.0, 0.0, 0.0)
    outline = l_panel.outline
    k = int(np.argmin(outline.sum(axis=1)))  # the corner at the lower left
    corner = outline[k]
    notch = corner + [[0.0, 0.03], [0.03, 0.03], [0.03, 0.0]]  # that corner cut off
    notched = np.vstack([outline[:k], notch, outline[k + 1 :]])
    frame, mask = _rendered(l_panel, pose, footprint=notched)
    registration = PlanarRegistration(l_panel, pad_radius_m=0.03)
    start = registration.flat_vertices(pose)
    without = registration.register(frame, mask, start, [])
    pad = ArmState([corner[0], corner[1], 0.05])
    with_pad = registration.register(frame, mask, start, [pad])
    assert with_pad.coverage > 0.99 > without.coverage


def test_the_flat_template_keeps_the_heights_of_the_meshs_raised_vertices(l_panel):
    registration = PlanarRegistration(l_panel)
    pose = PlanarPose(0.1, -0.05, 1.0)
    mesh = registration.flat_vertices(pose)
    mesh[:10, 2], mesh[10:20, 2] = 0.02, 0.003
    placed = registration.flat_vertices(pose, mesh, raised_height_m=0.005)
    np.testing.assert_array_equal(placed[:10, 2], 0.02)
    np.testing.assert_array_equal(placed[10:, 2], l_panel.vertices[10:, 2])
    np.testing.assert_array_equal(placed[:, :2], mesh[:, :2])


def test_a_mask_without_fabric_is_refused_without_a_warning(l_panel, recwarn):
    pose = PlanarPose(0.0, 0.0, 0.0)
    frame, mask = _rendered(l_panel, pose)
    registration = PlanarRegistration(l_panel)
    empty = np.zeros_like(mask)
    result = registration.register(frame, empty, registration.flat_vertices(pose), [])
    assert not result.accepted and result.coverage == 0.0 and result.containment == 0.0
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
