"""The learned estimator's per-frame time, split by stage, on simulated RGB-D frames.

Frames come from :class:`~hardware.sim.world.SimWorld` (default camera, 562-vertex panel): random
wrinkled states with both pads hovering over the fabric, and flat panels at random poses with
both pads pressing on them (where the planar registration runs). The model is the shipped
checkpoint ``perception/checkpoints/gat_default.safetensors`` when present, else an untrained
MeshGAT of the default configuration (same architecture, same cost). For each kind of frame, the
default estimator and the method's (registration off) run in turn: per stage (segmentation,
point cloud, rasterisation, GAT, registration, refinement; the target is < 50 ms per frame on 2
CPU cores), wall time, and the CPU time of the whole call (less sensitive to other jobs on a
shared machine); then the
GAT stage and the whole call with torch on one thread and with the BLAS libraries left unlimited
(two thread settings the estimator's defaults avoid), the model alone at batch 1 and one training
step at batch 16.
"""

import dataclasses
import time

import numpy as np
import torch

from app.config import SHIPPED_CHECKPOINT
from benchmarks.timing import median_ms
from control.impedance import ImpedanceController
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.gat import MeshGAT, MeshGATConfig
from perception.learned_estimator import (
    STAGES,
    LearnedEstimator,
    checkpoint_raster,
    load_learned_estimator,
)
from perception.learned_estimator_settings import LearnedEstimatorSettings
from perception.metrics import target_mesh
from perception.segmentation import GeometricSegmenter, GeometricSegmenterConfig
from perception.template import default_template

CHECKPOINT = SHIPPED_CHECKPOINT
FRAMES = 6
REPEATS = 15


def _frames(template, count: int):
    config = SimWorldConfig()
    world = SimWorld(config, template, (ImpedanceController(), ImpedanceController()))
    world.arms.connect()
    world.camera.connect()
    frames = []
    for seed in range(count):
        vertices = world.reset(seed=seed, neckline_deg=90.0 * seed)
        centre = vertices[:, :2].mean(axis=0)
        pads = np.array([[centre[0] - 0.08, centre[1], 0.03], [centre[0] + 0.08, centre[1], 0.03]])
        world.reset(vertices, pad_positions=pads)
        frames.append((world.camera.read(), world.arms.read()))
    return frames, config.physics.pad_radius_m


def _flat_frames(template, count: int):
    """Flat panels at random poses, both pads pressing on them 8 cm either side of the centre."""
    world = SimWorld(SimWorldConfig(), template, (ImpedanceController(), ImpedanceController()))
    world.arms.connect()
    world.camera.connect()
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(count):
        x, y, yaw = rng.uniform(-0.06, 0.06), rng.uniform(-0.05, 0.05), rng.uniform(-np.pi, np.pi)
        across = 0.08 * np.array([np.cos(yaw), np.sin(yaw)])
        pads = np.array([[x - across[0], y - across[1], 0.0], [x + across[0], y + across[1], 0.0]])
        world.reset(target_mesh(template, x, y, yaw), pad_positions=pads)
        frames.append((world.camera.read(), world.arms.read()))
    return frames


def _timed(estimators, frames, template):
    """Per estimator: per-stage seconds, wall seconds and CPU seconds of every call, in turn."""
    results = [({stage: [] for stage in STAGES}, [], []) for _ in estimators]
    for _ in range(REPEATS):
        for estimator, (per_stage, totals, cpu) in zip(estimators, results, strict=True):
            for frame, arms in frames:
                start, start_cpu = time.perf_counter(), time.process_time()
                estimate = estimator.estimate(frame, arms, 0.0, template.vertices)
                totals.append(time.perf_counter() - start)
                cpu.append(time.process_time() - start_cpu)
                if estimate is None:
                    raise RuntimeError("a benchmark frame gave no estimate")
                for stage in STAGES:
                    per_stage[stage].append(getattr(estimator.last_times, stage))
    return results


def main() -> None:
    torch.set_num_threads(2)
    template = default_template()
    frames, pad_radius = _frames(template, FRAMES)
    segmenter = GeometricSegmenter(GeometricSegmenterConfig().with_round_pads(pad_radius))
    method = LearnedEstimatorSettings(registration=None)
    if CHECKPOINT.is_file():
        estimator = load_learned_estimator(CHECKPOINT, template, segmenter=segmenter)
        without = load_learned_estimator(CHECKPOINT, template, segmenter=segmenter, config=method)
        print(f"model: {CHECKPOINT.name}")
    else:
        model = MeshGAT(template, MeshGATConfig())
        raster = checkpoint_raster({}, model)
        estimator = LearnedEstimator(model, template, raster, segmenter)
        without = LearnedEstimator(model, template, raster, segmenter, method)
        print("model: untrained MeshGAT, default config (no shipped checkpoint found)")
    print(
        f"{FRAMES} simulated frames of each kind x {REPEATS} repeats, estimator defaults (BLAS "
        "on 1 thread, torch on 2); the default estimator and the method's (registration off) "
        "in turn; medians"
    )
    for kind, kind_frames in (
        ("wrinkled, pads hovering", frames),
        ("flat, both pads pressing", _flat_frames(template, FRAMES)),
    ):
        timed = _timed((estimator, without), kind_frames, template)
        print(f"  {kind + ':':<36} {'default':>9}    {'method':>9}")
        for stage in STAGES:
            values = [1e3 * np.median(per_stage[stage]) for per_stage, _, _ in timed]
            print(f"  {stage:<36} {values[0]:9.2f} ms {values[1]:9.2f} ms")
        walls = [1e3 * np.median(totals) for _, totals, _ in timed]
        cpus = [1e3 * np.median(cpu) for _, _, cpu in timed]
        print(f"  {'whole estimate() call':<36} {walls[0]:9.2f} ms {walls[1]:9.2f} ms")
        print(f"  {'  its CPU time (all threads)':<36} {cpus[0]:9.2f} ms {cpus[1]:9.2f} ms")
    defaults = estimator.config
    for name, config in (
        ("torch on 1 thread", dataclasses.replace(defaults, torch_threads=1)),
        ("BLAS unlimited", dataclasses.replace(defaults, blas_threads=None)),
    ):
        estimator.config = config
        gat, totals = [], []
        for _ in range(2):
            for frame, arms in frames:
                start = time.perf_counter()
                estimator.estimate(frame, arms, 0.0, template.vertices)
                totals.append(time.perf_counter() - start)
                gat.append(estimator.last_times.gat)
        print(f"  {name + ', gat stage':<36} {1e3 * np.median(gat):9.2f} ms")
        print(f"  {name + ', whole call':<36} {1e3 * np.median(totals):9.2f} ms")
    estimator.config = defaults

    model = estimator.model
    size = model.config.image_size
    image = torch.rand(1, 1, size, size)
    with torch.no_grad():
        print(f"  {'MeshGAT forward, batch 1':<36} {median_ms(lambda: model(image), 11):9.2f} ms")
    model.train()
    batch = torch.rand(16, 1, size, size)
    optimizer = torch.optim.Adam(model.parameters(), lr=0.0)

    def step():
        optimizer.zero_grad()
        model.forward_rounds(batch)[-1].abs().mean().backward()
        optimizer.step()

    print(f"  {'training step, batch 16':<36} {median_ms(step, 3, 1):9.2f} ms")
    model.eval()


if __name__ == "__main__":
    main()
