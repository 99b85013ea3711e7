"""MACT's per-tick forward and training-step time, shipped CPU configuration against variants.

Inputs are synthetic frames of the default 562-vertex panel (target placed on the table, the
estimate a noisy copy, a 96 x 128 stored depth image); the networks are untrained (same cost).
Torch runs on two threads. Per configuration: the encoder's token count, the parameter count,
the median wall time of one ``select_action`` at batch 1 (one forward with temporal ensembling,
the per-tick cost; item 4's goal is <= 30 ms) and of one training step at batch 8 (forward,
L1 + KL, backward, AdamW step), each with the median process CPU time of the same calls (both
threads summed; on a shared machine it grows less than the wall time when others compete).
Variants: the method's full token layout at the CPU sizes (every vertex a token), a 128-token
``mesh_tokens``, ablation ii (no ``V̂``/``E_t`` tokens), ablation iii (ii with ``D^SEG`` as a
second channel) and the paper's GPU configuration (forward only).
"""

import time
from collections.abc import Callable

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from control.policies.mact.configuration_mact import MACTConfig, MACTPaperConfig
from control.policies.mact.features import ACTION, dataset_features
from control.policies.mact.modeling_mact import MACTPolicy
from control.policies.mact.network_mact import ACTION_IS_PAD
from perception.metrics import target_mesh
from perception.template import default_template

DEPTH_SHAPE = (1, 96, 128)
VARIANTS = {
    "shipped CPU (mact defaults)": (MACTConfig, {}),
    "full layout (mesh_tokens=None)": (MACTConfig, {"mesh_tokens": None}),
    "mesh_tokens=128": (MACTConfig, {"mesh_tokens": 128}),
    "ablation ii (use_mesh_tokens=False)": (MACTConfig, {"use_mesh_tokens": False}),
    "ablation iii (ii + use_segmented_depth)": (
        MACTConfig,
        {"use_mesh_tokens": False, "use_segmented_depth": True},
    ),
    "paper (mact_paper, stored 96x128 depth)": (MACTPaperConfig, {}),
}
NO_TRAINING_STEP = {"paper (mact_paper, stored 96x128 depth)"}


def _config(cls: type[MACTConfig], vertices: int, overrides: dict) -> MACTConfig:
    features = dataset_features(vertices, DEPTH_SHAPE)
    inputs = {
        key: PolicyFeature(FeatureType.STATE, tuple(ft["shape"]))
        for key, ft in features.items()
        if key != ACTION
    }
    outputs = {ACTION: PolicyFeature(FeatureType.ACTION, (8,))}
    return cls(device="cpu", input_features=inputs, output_features=outputs, **overrides)


def _batch(template, batch: int, chunk: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    targets, meshes = [], []
    for _ in range(batch):
        target = target_mesh(template, *rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.5, 0.5))
        targets.append(target)
        meshes.append(target + rng.normal(0.0, 0.01, target.shape))
    target, mesh = np.stack(targets), np.stack(meshes)
    depth = 1.0 - rng.uniform(0.0, 0.05, (batch, *DEPTH_SHAPE))
    arrays = {
        "observation.depth": depth,
        "observation.segmented_depth": np.where(depth < 0.98, depth, 0.0),
        "observation.state": rng.normal(0.0, 1.0, (batch, 24)),
        "observation.mesh": mesh,
        "observation.target_error": np.concatenate([target, target - mesh], axis=2),
        ACTION: rng.normal(0.0, 1.0, (batch, chunk, 8)),
    }
    tensors = {key: torch.from_numpy(value).float() for key, value in arrays.items()}
    tensors[ACTION_IS_PAD] = torch.zeros(batch, chunk, dtype=torch.bool)
    return tensors


def _median_ms(function: Callable[[], object], repeats: int, warmup: int = 2) -> str:
    """``"wall / cpu"`` medians of ``function()`` in milliseconds."""
    for _ in range(warmup):
        function()
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        function()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return f"{1000 * np.median(wall):.1f} / {1000 * np.median(cpu):.1f}"


def main() -> None:
    torch.set_num_threads(2)
    torch.manual_seed(0)
    template = default_template()
    vertices = len(template.vertices)
    rng = np.random.default_rng(0)
    print(
        f"median ms (wall / process CPU), torch {torch.__version__} on "
        f"{torch.get_num_threads()} threads, N = {vertices}"
    )
    print(
        f"  {'configuration':<42} {'tokens':>6} {'params':>8} {'tick (B=1)':>15} "
        f"{'train step (B=8)':>17}"
    )
    for label, (cls, overrides) in VARIANTS.items():
        config = _config(cls, vertices, overrides)
        policy = MACTPolicy(config)
        tick = _batch(template, 1, config.chunk_size, rng)
        policy.reset()
        repeats = 3 if label in NO_TRAINING_STEP else 15
        forward = _median_ms(lambda p=policy, b=tick: p.select_action(b), repeats)
        train = "-"
        if label not in NO_TRAINING_STEP:
            batch = _batch(template, 8, config.chunk_size, rng)
            optimizer = torch.optim.AdamW(policy.parameters(), lr=config.optimizer_lr)

            def step(p=policy, b=batch, o=optimizer) -> None:
                p.train()
                loss, _ = p(b)
                o.zero_grad()
                loss.backward()
                o.step()

            train = _median_ms(step, repeats=5, warmup=1)
        params = sum(p.numel() for p in policy.parameters()) / 1e6
        print(f"  {label:<42} {config.encoder_tokens:>6} {params:>7.2f}M {forward:>15} {train:>17}")
    coarse_ticks()


def _coarse_policy(config: MACTConfig, tick: dict[str, torch.Tensor], directory: str):
    """The coarse policy of an untrained MACT saved as a pretrained directory."""
    from control.policies.mact.coarse import MACTCoarseConfig
    from control.policies.mact.processor_mact import make_mact_pre_post_processors

    policy = MACTPolicy(config)
    policy.select_action(tick)  # the mesh tokens' clusters are chosen on the first forward
    stats = {
        key: {"mean": torch.zeros(size), "std": torch.ones(size)}
        for key, size in (("observation.state", 24), (ACTION, 8))
    }
    preprocessor, postprocessor = make_mact_pre_post_processors(config, dataset_stats=stats)
    for part in (policy, preprocessor, postprocessor):
        part.save_pretrained(directory)
    return MACTCoarseConfig(checkpoint=directory)


def coarse_ticks() -> None:
    """One coarse-phase tick on a simulated frame: adapter (+ segmentation) and forward."""
    import tempfile
    from dataclasses import replace

    from app.assembly import assemble
    from app.config import RunConfig
    from control.policies.base import CoarseObservation, CoarsePolicyContext
    from perception.estimator import FabricEstimate, OracleConfig

    run = assemble(replace(RunConfig(), estimator=OracleConfig()))
    try:
        target = run.target_meshes[0]
        estimate = FabricEstimate.from_vertices(run.cell.observer.vertices(), target, 0.0)
        observation = CoarseObservation(
            target, estimate, run.cell.camera.read(), run.cell.arms.read(), 0.0
        )
        template, pad_radius_m = run.template, run.cell.pad_radius_m
    finally:
        run.close()
    rng = np.random.default_rng(1)
    print("\n  one coarse tick on a simulated 640 x 480 frame (MACTCoarsePolicy.act), median ms")
    for label in ("shipped CPU (mact defaults)", "ablation iii (ii + use_segmented_depth)"):
        cls, overrides = VARIANTS[label]
        config = _config(cls, len(template.vertices), overrides)
        with tempfile.TemporaryDirectory() as directory:
            tick = _batch(template, 1, config.chunk_size, rng)
            context = CoarsePolicyContext(template, pad_radius_m)
            coarse = _coarse_policy(config, tick, directory).build(context)
            adapter = _median_ms(lambda c=coarse: c.frame(observation), repeats=15)
            act = _median_ms(lambda c=coarse: c.act(observation), repeats=15)
        print(f"  {label:<42} adapter {adapter:>13}   whole act {act:>13}")
