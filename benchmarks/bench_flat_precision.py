"""How precisely the learned estimator sees a flat panel lying exactly on its target.

Run: ``.venv/bin/python -m benchmarks.bench_flat_precision`` (or ``python -m benchmarks
flat_precision``). Twenty flat panels at random poses in the camera's view (seeded), both pads at
home, one frame each from the default simulated camera (its noise seeded per frame); the
estimator with the shipped checkpoint, by default (planar registration on) and as the method
(registration off), on the same frames. Prints, per estimator, the medians over the frames of the
estimated ‖ē‖ (the panel lies on its target, so this is the error servoing would finish with),
the MVE against the true mesh and the yaw error, and how many frames the registration accepted.
"""

from __future__ import annotations

import numpy as np

from app.config import SHIPPED_CHECKPOINT
from control.impedance import ImpedanceController
from hardware.sim.camera import CameraConfig, SimCamera
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.estimator import EstimatorContext
from perception.learned_estimator_config import LearnedEstimatorConfig
from perception.metrics import target_mesh
from perception.template import default_template

PANELS = 20
SEED = 1


def _frames(world: SimWorld, template):
    rng = np.random.default_rng(SEED)
    for k in range(PANELS):
        x, y = rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06)
        target = target_mesh(template, x, y, rng.uniform(-np.pi, np.pi))
        world.reset(target)
        with SimCamera(CameraConfig(), world.scene, seed=k) as camera:
            yield camera.read(), target, world.truth.vertices()


def main() -> None:
    if not SHIPPED_CHECKPOINT.is_file():
        print(f"needs the shipped checkpoint {SHIPPED_CHECKPOINT}")
        return
    template = default_template()
    world = SimWorld(SimWorldConfig(), template, (ImpedanceController(), ImpedanceController()))
    world.arms.connect()
    arms = world.arms.read()
    context = EstimatorContext(template, world.config.physics.pad_radius_m)
    estimators = {
        "default (registration on)": LearnedEstimatorConfig(checkpoint=SHIPPED_CHECKPOINT),
        "method (registration off)": LearnedEstimatorConfig(
            checkpoint=SHIPPED_CHECKPOINT, registration=None
        ),
    }
    built = {name: config.build(context) for name, config in estimators.items()}
    rows = {name: [] for name in built}
    accepted = 0
    for frame, target, truth in _frames(world, template):
        for name, estimator in built.items():
            estimate = estimator.estimate(frame, arms, 0.0, target)
            yaw = np.degrees(abs(estimate.pose_error.as_vector()[-1]))
            mve = np.linalg.norm(estimate.vertices - truth, axis=1).mean()
            rows[name].append((estimate.mean_error_norm, mve, yaw))
            registration = getattr(estimator, "last_registration", None)
            accepted += registration is not None and registration.accepted
    print(f"{PANELS} flat panels on their targets, pads at home, default camera; medians")
    print(f"  {'estimator':<28} {'‖ē‖':>9} {'MVE':>9} {'yaw error':>10}")
    for name, values in rows.items():
        error, mve, yaw = np.median(np.array(values), axis=0)
        print(f"  {name:<28} {1e3 * error:6.2f} mm {1e3 * mve:6.2f} mm {yaw:7.2f} deg")
    print(f"  registration accepted on {accepted} of {PANELS} frames")


if __name__ == "__main__":
    main()
