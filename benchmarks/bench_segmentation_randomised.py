"""The default segmenter's IoU on domain-randomised simulated frames and on the same states.

States: :class:`~hardware.sim.world.SimWorld` (default camera, 562-vertex panel) in random
wrinkled states (seeds 0..39, necklines 0/90/180/270 degrees), both pads hovering 3 cm above the
fabric 8 cm either side of its centre. Each state is seen by the world's own camera (fixed
appearance) and by a camera with the default
:class:`~hardware.sim.randomisation.DomainRandomisation`, seeded with the state's seed (so each
frame draws another appearance and pose). The truth is each camera's own label image (the
renderer's fabric pixels). The segmenters are
``GeometricSegmenter(GeometricSegmenterConfig().with_round_pads(pad_radius))``, untuned, with
each colour model (``fabric_cluster``, the default, and ``table``) on the same frames.
"""

import dataclasses
import time

import numpy as np

from control.impedance import ImpedanceController
from hardware.sim.camera import SimCamera
from hardware.sim.randomisation import DomainRandomisation
from hardware.sim.render import LABEL_FABRIC
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.segmentation import (
    COLOUR_MODELS,
    GeometricSegmenter,
    GeometricSegmenterConfig,
    mask_iou,
)
from perception.template import default_template

STATES = 40


def _ious(count: int) -> tuple[dict[str, list[float]], float]:
    """IoU per state of each (colour model, appearance), and the randomised camera's read time."""
    config = SimWorldConfig()
    world = SimWorld(config, default_template(), (ImpedanceController(), ImpedanceController()))
    world.arms.connect()
    world.camera.connect()
    randomised = dataclasses.replace(config.camera, randomisation=DomainRandomisation())
    base = GeometricSegmenterConfig().with_round_pads(config.physics.pad_radius_m)
    segmenters = {
        model: GeometricSegmenter(dataclasses.replace(base, colour_model=model))
        for model in COLOUR_MODELS
    }
    ious: dict[str, list[float]] = {}
    read_s = []
    for seed in range(count):
        vertices = world.reset(seed=seed, neckline_deg=90.0 * (seed % 4))
        centre = vertices[:, :2].mean(axis=0)
        pads = np.array([[centre[0] - 0.08, centre[1], 0.03], [centre[0] + 0.08, centre[1], 0.03]])
        world.reset(vertices, pad_positions=pads)
        state = world.arms.read()
        arms = (state.left, state.right)
        frame = world.camera.read()
        truth = world.truth.fabric_mask()
        for model, segmenter in segmenters.items():
            iou = mask_iou(segmenter.segment(frame, arms), truth)
            ious.setdefault(f"{model}, fixed appearance", []).append(iou)
        camera = SimCamera(randomised, world.scene, seed=seed)
        camera.connect()
        start = time.perf_counter()
        frame = camera.read()
        read_s.append(time.perf_counter() - start)
        truth = camera.render().labels == LABEL_FABRIC
        for model, segmenter in segmenters.items():
            iou = mask_iou(segmenter.segment(frame, arms), truth)
            ious.setdefault(f"{model}, randomised", []).append(iou)
    return ious, float(np.median(read_s))


def main() -> None:
    """Print the median and 10th-percentile IoU with and without randomisation."""
    all_ious, read_s = _ious(STATES)
    for name, ious in all_ious.items():
        print(
            f"{name:>32}: IoU median {np.median(ious):.3f}, 10th percentile "
            f"{np.percentile(ious, 10):.3f}, min {min(ious):.3f} over {len(ious)} frames"
        )
    print(f"randomised camera read: median {1000.0 * read_s:.0f} ms per frame")
