"""The learned estimator on frames of a camera at another height, tilt and resolution.

The other camera's pose comes from the calibration (a ChArUco board on the table), not from the
simulator; the same panel states are estimated from both cameras and compared with the true mesh.
"""

import dataclasses

import numpy as np
import pytest

from app.config import SHIPPED_CHECKPOINT
from control.impedance import ImpedanceController
from hardware.charuco_board import CharucoBoardConfig
from hardware.sim import shapes
from hardware.sim.camera import CameraConfig, SimCamera, StaticScene
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.camera_calibration import calibrate_camera
from perception.estimator import EstimatorContext
from perception.learned_estimator_config import LearnedEstimatorConfig

MVE_AGREEMENT_M = 0.002
OTHER = CameraConfig(  # 25 cm higher, looking down 16 degrees off vertical, 848 x 480
    width=848,
    height=480,
    fov_x_deg=69.0,
    fov_y_deg=42.0,
    position=(0.15, -0.35, 1.25),
    target=(0.0, 0.0, 0.0),
)


NOISE_SEEDS = range(5)
"""Sensor-noise seeds per camera: one frame's estimate varies with its noise (a few mm per
vertex), so each camera's error is the median over these frames."""


@pytest.fixture(scope="module")
def setting(template):
    world = SimWorld(SimWorldConfig(), template, (ImpedanceController(), ImpedanceController()))
    board = CharucoBoardConfig(center_m=(0.0, 0.0))
    seen = SimCamera(
        dataclasses.replace(OTHER, board=board), StaticScene((shapes.table((1.6, 1.2)),))
    )
    seen.connect()
    calibration = calibrate_camera([seen.read()], board)
    assert calibration.accepted, calibration.refusal
    estimator = LearnedEstimatorConfig(checkpoint=SHIPPED_CHECKPOINT).build(
        EstimatorContext(template, world.config.physics.pad_radius_m)
    )
    world.arms.connect()
    return world, calibration.pose.camera_to_world, estimator


def _frames(camera: CameraConfig, world: SimWorld, pose: np.ndarray | None):
    for seed in NOISE_SEEDS:
        with SimCamera(camera, world.scene, seed=seed) as sim_camera:
            frame = sim_camera.read()
        yield frame if pose is None else dataclasses.replace(frame, camera_to_world=pose)


@pytest.mark.parametrize("state", ["flat", "wrinkled"])
def test_estimates_from_a_calibrated_camera_elsewhere_are_as_good_as_from_the_default(
    setting, template, state
):
    world, calibrated, estimator = setting
    if state == "flat":
        world.reset(template.vertices)
    else:
        world.reset(seed=0)
    truth = world.truth.vertices()
    arms = world.arms.read()

    def estimates(camera, pose):
        return [
            estimator.estimate(frame, arms, 0.0, template.vertices).vertices
            for frame in _frames(camera, world, pose)
        ]

    default = estimates(CameraConfig(), None)
    elsewhere = estimates(OTHER, calibrated)
    mve_default = np.median([np.linalg.norm(v - truth, axis=1).mean() for v in default])
    mve_elsewhere = np.median([np.linalg.norm(v - truth, axis=1).mean() for v in elsewhere])
    centroids = [
        np.linalg.norm(a.mean(0) - b.mean(0)) for a, b in zip(default, elsewhere, strict=True)
    ]
    print(
        f"{state}: median MVE {mve_default * 1e3:.2f} mm (default) vs {mve_elsewhere * 1e3:.2f} mm "
        f"(other camera); median centroid shift {np.median(centroids) * 1e3:.2f} mm"
    )
    assert abs(mve_elsewhere - mve_default) < MVE_AGREEMENT_M
    assert mve_default < 0.02 and np.median(centroids) < MVE_AGREEMENT_M
