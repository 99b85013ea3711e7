"""The default segmenter's IoU on domain-randomised simulated frames and on the same states.

States: :class:`~hardware.sim.world.SimWorld` (default camera, 562-vertex panel) in random
wrinkled states (seeds 0..39, necklines 0/90/180/270 degrees), both pads hovering 3 cm above the
fabric 8 cm either side of its centre. Each state is seen by the world's own camera (fixed
appearance) and by a camera with the default
:class:`~hardware.sim.randomisation.DomainRandomisation`, seeded with the state's seed (so each
frame draws another appearance and pose). The truth is each camera's own label image (the
renderer's fabric pixels). The segmenter is
``GeometricSegmenter(GeometricSegmenterConfig().with_round_pads(pad_radius))``, untuned.
"""

import dataclasses
import time

import numpy as np

from control.impedance import ImpedanceController
from hardware.sim.camera import SimCamera
from hardware.sim.randomisation import DomainRandomisation
from hardware.sim.render import LABEL_FABRIC
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.segmentation import GeometricSegmenter, GeometricSegmenterConfig, mask_iou
from perception.template import default_template

STATES = 40


def _ious(count: int) -> tuple[list[float], list[float], float]:
    """IoU per state without and with randomisation, and the randomised camera's read time."""
    config = SimWorldConfig()
    world = SimWorld(config, default_template(), (ImpedanceController(), ImpedanceController()))
    world.arms.connect()
    world.camera.connect()
    randomised = dataclasses.replace(config.camera, randomisation=DomainRandomisation())
    segmenter = GeometricSegmenter(
        GeometricSegmenterConfig().with_round_pads(config.physics.pad_radius_m)
    )
    fixed, varied, read_s = [], [], []
    for seed in range(count):
        vertices = world.reset(seed=seed, neckline_deg=90.0 * (seed % 4))
        centre = vertices[:, :2].mean(axis=0)
        pads = np.array([[centre[0] - 0.08, centre[1], 0.03], [centre[0] + 0.08, centre[1], 0.03]])
        world.reset(vertices, pad_positions=pads)
        state = world.arms.read()
        arms = (state.left, state.right)
        frame = world.camera.read()
        fixed.append(mask_iou(segmenter.segment(frame, arms), world.truth.fabric_mask()))
        camera = SimCamera(randomised, world.scene, seed=seed)
        camera.connect()
        start = time.perf_counter()
        frame = camera.read()
        read_s.append(time.perf_counter() - start)
        truth = camera.render().labels == LABEL_FABRIC
        varied.append(mask_iou(segmenter.segment(frame, arms), truth))
    return fixed, varied, float(np.median(read_s))


def main() -> None:
    """Print the median and 10th-percentile IoU with and without randomisation."""
    fixed, varied, read_s = _ious(STATES)
    for name, ious in (("fixed appearance", fixed), ("randomised", varied)):
        print(
            f"{name:>17}: IoU median {np.median(ious):.3f}, 10th percentile "
            f"{np.percentile(ious, 10):.3f}, min {min(ious):.3f} over {len(ious)} frames"
        )
    print(f"randomised camera read: median {1000.0 * read_s:.0f} ms per frame")
