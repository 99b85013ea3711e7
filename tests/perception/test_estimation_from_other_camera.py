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
    other = SimCamera(OTHER, world.scene, seed=1)
    estimator = LearnedEstimatorConfig(checkpoint=SHIPPED_CHECKPOINT).build(
        EstimatorContext(template, world.config.physics.pad_radius_m)
    )
    world.arms.connect()
    world.camera.connect()
    other.connect()
    return world, other, calibration.pose.camera_to_world, estimator


@pytest.mark.parametrize("state", ["flat", "wrinkled"])
def test_estimates_from_a_calibrated_camera_elsewhere_are_as_good_as_from_the_default(
    setting, template, state
):
    world, other, calibrated, estimator = setting
    if state == "flat":
        world.reset(template.vertices)
    else:
        world.reset(seed=0)
    truth = world.truth.vertices()
    arms = world.arms.read()
    frame = dataclasses.replace(other.read(), camera_to_world=calibrated)
    assert not np.allclose(frame.intrinsics.matrix, world.camera.read().intrinsics.matrix)
    default = estimator.estimate(world.camera.read(), arms, 0.0, template.vertices).vertices
    elsewhere = estimator.estimate(frame, arms, 0.0, template.vertices).vertices
    mve_default = np.linalg.norm(default - truth, axis=1).mean()
    mve_elsewhere = np.linalg.norm(elsewhere - truth, axis=1).mean()
    between = np.linalg.norm(elsewhere - default, axis=1).mean()
    print(
        f"{state}: MVE {mve_default * 1e3:.2f} mm (default) vs {mve_elsewhere * 1e3:.2f} mm "
        f"(other camera), {between * 1e3:.2f} mm between the estimates"
    )
    assert abs(mve_elsewhere - mve_default) < MVE_AGREEMENT_M
    assert mve_default < 0.02 and between < 0.02
