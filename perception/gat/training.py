"""Training of :class:`~perception.gat.MeshGAT` on synthetic depth–mesh data (``rtff train-gat``).

The loss (:mod:`perception.gat.losses`) is that of section IV-A of the method (eq. 4 to 6) on
the predicted mesh,

    ``L = L_Vtx + λ_k L_Key + λ_c L_Cham``,

plus ``L_Vtx + λ_k L_Key`` of the model's earlier stages (its rigid stage and intermediate
rounds), with ``L_Vtx`` the mean ℓ1 norm of the vertex errors, ``L_Key`` the same over the
template's keypoints and ``L_Cham`` the one-sided Chamfer distance from ``Q^SIM`` (points of the
augmented height image, so occluded pixels give none) to the predicted vertices. The model's
orientation scorer learns alongside with a binary cross-entropy ``λ_o L_Orient`` (its weights
are its own, so the term does not compete with the others) on the model's candidate frames of
each image, labelled upright within 30° of the true orientation. The rounds learn in the
candidate frame nearest to the true orientation, the frame that inference gives them when the
scorer is right. Training uses the
augmentations of :func:`perception.datasets.training_augmentation`; validation runs every epoch
on the validation split under a fixed draw of occlusions (0–40 %) and depth noise, and picks
the best checkpoint by its mean vertex error. The test split is never read here.

Outputs in ``--out``: ``best.safetensors`` and ``last.safetensors`` (see
:func:`perception.gat.checkpoint.save_checkpoint`), ``last.optimizer.safetensors`` (Adam's
moments and the epoch, for ``--resume``), ``history.json`` (one record per epoch) and
``model_card.md``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch.utils.data import DataLoader, Subset

from perception.datasets import (
    Compose,
    DepthMeshDataset,
    GaussianDepthNoise,
    RandomOcclusion,
    dataset_template,
    read_template,
    template_header,
    training_augmentation,
)
from perception.gat import (
    CheckpointError,
    MeshGAT,
    MeshGATConfig,
    is_flipped,
    load_checkpoint,
    rigid_yaw,
    save_checkpoint,
    template_identity,
)
from perception.gat.data_parallel import training_runner
from perception.gat.losses import (
    DepthPoints,
    LossWeights,
    orientation_loss,
    training_frames,
    training_loss,
)
from perception.gat.panels import PanelBatchSampler, concatenated, dataset_roots
from perception.provenance import code_version, describe
from perception.rasterize import RasterConfig
from perception.template import TemplateMesh

LR_SCHEDULES = ("constant", "cosine")


@dataclass(frozen=True)
class TrainConfig:
    """What ``rtff train-gat`` does.

    Attributes:
        data: the dataset directory (:mod:`perception.datasets`), or a folder of datasets, one
            per panel (:mod:`perception.gat.panels`): the model then serves any panel.
        out: where checkpoints, history and the model card go.
        epochs: training epochs (in total, counting those of a resumed run).
        batch_size: samples per step.
        learning_rate: Adam's (peak) learning rate.
        lr_schedule: ``"constant"`` or ``"cosine"`` (decay to 1 % over ``epochs``).
        weights: loss weights.
        chamfer_points: points drawn per image for ``L_Cham``.
        seed: seed of the weights, the shuffling and the augmentations.
        threads: torch CPU threads.
        device: ``"auto"`` (CUDA when present), ``"cpu"`` or ``"cuda"``.
        max_minutes: stop after the epoch that would end past this wall time (None: no limit).
        resume: continue from ``out/last.safetensors`` and its optimiser state.
        model: the model's sizes (the image geometry comes from the dataset).
        init: start from this checkpoint's weights and model config (trained for any panel;
            a new panel's model is best started from the shipped one); None: random weights.
        progress: show tqdm bars.
        accelerate: run through Hugging Face accelerate (data-parallel over the processes of
            ``accelerate launch``; one process: the same training as without it).
    """

    data: Path
    out: Path
    epochs: int = 50
    batch_size: int = 16
    learning_rate: float = 1e-4
    lr_schedule: str = "constant"
    weights: LossWeights = field(default_factory=LossWeights)
    chamfer_points: int = 1024
    seed: int = 0
    threads: int = 2
    device: str = "auto"
    max_minutes: float | None = None
    resume: bool = False
    model: MeshGATConfig = field(default_factory=MeshGATConfig)
    init: Path | None = None
    progress: bool = True
    accelerate: bool = False

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "chamfer_points", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.learning_rate > 0.0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {self.device!r}")
        if self.max_minutes is not None and not self.max_minutes > 0.0:
            raise ValueError(f"max_minutes must be > 0, got {self.max_minutes}")
        if self.init is not None and self.resume:
            raise ValueError("init starts a new run and resume continues one: give one of them")


def validation_transform(raster: RasterConfig) -> Compose:
    """The validation draw: occlusions of 0–40 % of the fabric and the depth noise of training."""
    return Compose((RandomOcclusion((0.0, 0.4)), GaussianDepthNoise(raster=raster)))


class InMemoryDataset(DepthMeshDataset):
    """A :class:`~perception.datasets.DepthMeshDataset` whose samples are read once, in order.

    Shuffled access to a sharded dataset would reload a shard for nearly every item; reading the
    split up front costs one pass over the files.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._samples = [super(InMemoryDataset, self).sample(i) for i in range(len(self))]

    def sample(self, item: int):  # noqa: D102
        return self._samples[item]


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA when it is available, else the CPU."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda was asked for, but torch sees no CUDA device")
    return torch.device(name)


def check_dataset_template(dataset: DepthMeshDataset, template: TemplateMesh) -> None:
    """Refuse a dataset made for another template (its vertices' hash differs)."""
    header = dataset.header["template"]
    if header.get("vertices_sha1") != template_header(template)["vertices_sha1"]:
        raise ValueError(
            f"dataset {dataset.root} was made for template {header['name']!r} with "
            f"{header['n_vertices']} vertices, not for {template.name!r} with "
            f"{template.n_vertices} (or the vertices differ)"
        )


@torch.no_grad()
def evaluate_panels(
    model: MeshGAT,
    loaders: list[DataLoader],
    templates: list[TemplateMesh],
    device: torch.device,
    gather: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> dict[str, float]:
    """:func:`evaluate_split` over each panel's loader with its template, averaged per sample."""
    if len(templates) == 1:
        return evaluate_split(model, loaders[0], device, gather)
    totals: dict[str, float] = {}
    counts: dict[str, int] = {}
    for loader, template in zip(loaders, templates, strict=True):
        model.use_template(template)
        count = len(loader.dataset)
        for name, value in evaluate_split(model, loader, device, gather).items():
            totals[name] = totals.get(name, 0.0) + value * count
            counts[name] = counts.get(name, 0) + count
    return {name: totals[name] / counts[name] for name in totals}


@torch.no_grad()
def evaluate_split(
    model: MeshGAT,
    loader: DataLoader,
    device: torch.device,
    gather: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> dict[str, float]:
    """Mean vertex and keypoint errors (metres) of the model over a loader.

    Also the fraction of images whose canonical frame is more than 90° from the panel's
    orientation (``flip_rate``).

    Args:
        model: the model.
        loader: the batches (this process's share of them, in a data-parallel run).
        device: where the model is.
        gather: joins every process's per-sample values of a batch (accelerate's
            ``gather_for_metrics``); None: this process has every batch.
    """
    gather = gather or (lambda values: values)
    model.eval()
    errors, keypoint_errors, flips = [], [], []
    for batch in loader:
        depth, truth = batch["depth"].to(device), batch["mesh"].to(device)
        predicted, frames = model.predict_with_frames(depth)
        distances = torch.linalg.vector_norm(predicted - truth, dim=-1)
        errors.append(gather(distances.mean(dim=1)).cpu())
        flips.append(gather(is_flipped(frames, rigid_yaw(model.rest, truth))).cpu())
        if model.keypoints.numel():
            keypoint_errors.append(gather(distances[:, model.keypoints].mean(dim=1)).cpu())
    result = {
        "mve_m": float(torch.cat(errors).mean()),
        "flip_rate": float(torch.cat(flips).float().mean()),
    }
    if keypoint_errors:
        result["mke_m"] = float(torch.cat(keypoint_errors).mean())
    return result


def learning_rate_at(config: TrainConfig, epoch: int) -> float:
    """The learning rate of an epoch (0-based) under the configured schedule."""
    if config.lr_schedule == "constant":
        return config.learning_rate
    progress = epoch / max(config.epochs - 1, 1)
    return config.learning_rate * (0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * progress)))


def save_optimizer(path: Path, model: MeshGAT, optimizer: torch.optim.Adam, state: dict) -> None:
    """Adam's moments by parameter name, with the training state (epoch, ...) in the metadata."""
    names = {id(p): name for name, p in model.named_parameters()}
    tensors = {}
    for group in optimizer.param_groups:
        for parameter in group["params"]:
            moments = optimizer.state.get(parameter)
            if not moments:
                continue
            name = names[id(parameter)]
            tensors[f"{name}/exp_avg"] = moments["exp_avg"].detach().cpu().contiguous()
            tensors[f"{name}/exp_avg_sq"] = moments["exp_avg_sq"].detach().cpu().contiguous()
            tensors[f"{name}/step"] = torch.as_tensor(moments["step"]).reshape(1).float().cpu()
    temporary = path.with_name(f".{path.name}.tmp")
    save_file(tensors, str(temporary), metadata={"state": json.dumps(state)})
    temporary.replace(path)


def load_optimizer(path: Path, model: MeshGAT, optimizer: torch.optim.Adam) -> dict:
    """Restore what :func:`save_optimizer` wrote; returns the training state."""
    from safetensors import safe_open

    if not path.is_file():
        raise CheckpointError(f"cannot resume: {path} is missing")
    with safe_open(str(path), framework="pt") as handle:
        state = json.loads((handle.metadata() or {})["state"])
    tensors = load_file(str(path))
    device = next(model.parameters()).device
    for name, parameter in model.named_parameters():
        if f"{name}/exp_avg" not in tensors:
            continue
        optimizer.state[parameter] = {
            "step": tensors[f"{name}/step"].reshape(()).clone(),
            "exp_avg": tensors[f"{name}/exp_avg"].to(device),
            "exp_avg_sq": tensors[f"{name}/exp_avg_sq"].to(device),
        }
    return state


class TrainingStep(torch.nn.Module):
    """One step's loss as a module's ``forward``, so that a data-parallel wrapper sees the step.

    DistributedDataParallel averages the gradients of what runs through its ``forward``; the
    model's rounds, orientation scorer and candidate frames are other methods, so the step
    wraps them all.

    Args:
        model: the model being trained.
        weights: the loss weights.
        depth_points: draws the Chamfer term's points of each image.
    """

    def __init__(self, model: MeshGAT, weights: LossWeights, depth_points: DepthPoints) -> None:
        super().__init__()
        self.model = model
        self.weights = weights
        self.depth_points = depth_points

    def forward(
        self, depth: torch.Tensor, truth: torch.Tensor, generator: torch.Generator
    ) -> tuple[torch.Tensor, object, torch.Tensor]:
        """The total loss, its terms (:func:`training_loss`'s) and ``L_Orient`` of a batch."""
        model = self.model
        points, valid = self.depth_points(depth, generator)
        with torch.no_grad():
            candidates = model.candidate_yaws(depth)
            true_yaw = rigid_yaw(model.rest, truth)
        frames = training_frames(candidates, true_yaw)
        terms = training_loss(
            model.forward_rounds(depth, frames), truth, model.keypoints, points, valid, self.weights
        )
        orientation = orientation_loss(model, depth, candidates, true_yaw, generator)
        return terms.total + self.weights.orientation * orientation, terms, orientation


def panel_templates(
    roots: list[Path], template: TemplateMesh | None
) -> tuple[list[TemplateMesh], list[DepthMeshDataset]]:
    """The template of each dataset and a probe of its training split.

    One dataset: ``template`` (default: the one it stores, or the shipped panel with its vertex
    count), checked against it. Several: each dataset's own stored template.

    Raises:
        ValueError: a dataset of another template, or images of different geometries.
    """
    probes = [DepthMeshDataset(root, "train") for root in roots]
    if len(roots) == 1:
        templates = [template or dataset_template(roots[0])]
    elif template is not None:
        raise ValueError(f"{len(roots)} panels' datasets: each brings its template, give none")
    else:
        templates = [read_template(root) for root in roots]
    for probe, panel in zip(probes, templates, strict=True):
        check_dataset_template(probe, panel)
        if probe.raster != probes[0].raster:
            raise ValueError(
                f"dataset {probe.root} has images of {probe.raster}, {probes[0].root} of "
                f"{probes[0].raster}: panels trained together need one image geometry"
            )
    return templates, probes


def train(
    config: TrainConfig, template: TemplateMesh | None = None, command: str | None = None
) -> dict:
    """Train (or resume) and write the outputs; returns the final training state.

    With a folder of datasets, one per panel, every batch is of one panel, the model's template
    follows the batch and the checkpoints serve any panel.

    With ``config.accelerate`` the run goes through Hugging Face accelerate: under ``accelerate
    launch`` each process trains on its share of every epoch's batches (``batch_size`` each)
    and the gradients are averaged; the metrics are gathered over the processes and the main
    process alone writes the outputs, in the same format.

    Args:
        config: what to do.
        template: the panel of a single dataset (default: the one it stores).
        command: the command line recorded in the model card.

    Raises:
        ValueError: the dataset does not fit the template, or several processes were launched
            without ``accelerate``.
        perception.gat.CheckpointError: ``resume`` without a usable last checkpoint.
    """
    torch.set_num_threads(config.threads)
    runner = training_runner(config.accelerate, resolve_device(config.device))
    device = runner.device
    torch.manual_seed(config.seed)
    roots = dataset_roots(config.data)
    templates, probes = panel_templates(roots, template)
    several = len(roots) > 1
    if several and config.accelerate:
        raise ValueError(
            "training across several panels runs in one process: leave out --accelerate"
        )
    raster = probes[0].raster
    model_config = replace(config.model, image_size=raster.resolution, extent_m=raster.extent_m)
    train_sets = [
        InMemoryDataset(root, "train", training_augmentation(raster), config.seed) for root in roots
    ]
    val_sets = [
        InMemoryDataset(root, "val", validation_transform(raster), config.seed) for root in roots
    ]
    for root, train_set, val_set in zip(roots, train_sets, val_sets, strict=True):
        if len(train_set) == 0 or len(val_set) == 0:
            raise ValueError(f"dataset {root} needs train and val samples (>= 10 samples)")
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    model = MeshGAT(templates[0], model_config).to(device)
    if config.init is not None:
        model, _ = load_checkpoint(config.init, templates[0], device, any_template=True)
        if (model.config.image_size, model.config.extent_m) != (
            raster.resolution,
            raster.extent_m,
        ):
            raise ValueError(
                f"--init {config.init} was trained on {model.config.image_size}² images over "
                f"{model.config.extent_m} m, the data are {raster.resolution}² over "
                f"{raster.extent_m} m"
            )
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    state = {"epoch": 0, "best_mve_m": math.inf, "best_epoch": None, "seconds": 0.0}
    history: list[dict] = []
    if config.resume:
        model, _ = load_checkpoint(out / "last.safetensors", templates[0], device)
        if model.config != model_config:
            raise CheckpointError(f"{out / 'last.safetensors'} was made with another model config")
        optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
        state = load_optimizer(out / "last.optimizer.safetensors", model, optimizer)
        history = json.loads((out / "history.json").read_text())
    state["commands"] = [*state.get("commands", []), command or "rtff train-gat"]
    state["datasets"] = [*state.get("datasets", []), str(config.data)]
    state["starts"] = [*state.get("starts", []), state["epoch"] + 1]
    generator = torch.Generator().manual_seed(config.seed + 7919 * state["epoch"])
    # The shuffling draws from a generator of its own: accelerate's loader fetches a batch
    # ahead, which would otherwise move the sampler's draws in between the loss's.
    shuffling = torch.Generator().manual_seed(config.seed + 7919 * state["epoch"] + 1)
    # The loaders see the datasets through a Subset: accelerate's loader sets the epoch of a
    # dataset it can see, counting its own passes from 0, and the loop sets the epochs itself
    # (the validation draw stays fixed; a resumed run goes on from its epoch).
    if several:
        loader = DataLoader(
            concatenated(train_sets),
            batch_sampler=PanelBatchSampler(
                [len(d) for d in train_sets], config.batch_size, shuffling
            ),
        )
    else:
        loader = DataLoader(
            Subset(train_sets[0], range(len(train_sets[0]))),
            batch_size=config.batch_size,
            shuffle=True,
            drop_last=True,
            generator=shuffling,
        )
    val_loaders = [
        DataLoader(Subset(d, range(len(d))), batch_size=config.batch_size) for d in val_sets
    ]
    step = TrainingStep(model, config.weights, DepthPoints(raster, config.chamfer_points))
    step, stepper, loader, *val_loaders = runner.prepare(step, optimizer, loader, *val_loaders)
    panels = [template_identity(t) for t in templates] if several else None
    main = runner.is_main_process
    started = time.perf_counter()
    epoch_seconds = 0.0
    from tqdm import tqdm

    for epoch in range(state["epoch"], config.epochs):
        elapsed = state["seconds"] + time.perf_counter() - started
        late = config.max_minutes and elapsed + epoch_seconds > 60.0 * config.max_minutes
        if runner.reduce(torch.tensor([float(bool(late))], device=device), "sum").item() > 0:
            break
        epoch_start = time.perf_counter()
        for group in optimizer.param_groups:
            group["lr"] = learning_rate_at(config, epoch)
        for train_set in train_sets:
            train_set.set_epoch(epoch)
        step.train()
        sums = np.zeros(5)
        bar = tqdm(
            loader,
            desc=f"epoch {epoch + 1}/{config.epochs}",
            disable=not (config.progress and runner.is_local_main_process),
        )
        for batch in bar:
            depth, truth = batch["depth"].to(device), batch["mesh"].to(device)
            if several:
                runner.unwrap_model(step).model.use_template(templates[int(batch["panel"][0])])
            total, terms, orientation = step(depth, truth, generator)
            stepper.zero_grad(set_to_none=True)
            runner.backward(total)
            stepper.step()
            sums += [
                float(total.detach()),
                terms.vertex,
                terms.keypoint,
                terms.chamfer,
                float(orientation.detach()),
            ]
            bar.set_postfix(loss=f"{float(total.detach()):.4f}", vtx_mm=f"{terms.vertex * 1e3:.1f}")
        sums /= max(len(loader), 1)
        sums = runner.reduce(torch.tensor(sums, device=device), "mean").cpu().numpy()
        trained = runner.unwrap_model(step).model
        metrics = evaluate_panels(
            trained, val_loaders, templates, device, runner.gather_for_metrics
        )
        epoch_seconds = time.perf_counter() - epoch_start
        record = {
            "epoch": epoch + 1,
            "learning_rate": learning_rate_at(config, epoch),
            "train_loss": float(sums[0]),
            "train_vertex_m": float(sums[1]),
            "train_keypoint_m": float(sums[2]),
            "train_chamfer_m": float(sums[3]),
            "train_orientation": float(sums[4]),
            **{f"val_{k}": v for k, v in metrics.items()},
            "seconds": epoch_seconds,
        }
        history.append(record)
        state["epoch"] = epoch + 1
        state["seconds"] += epoch_seconds
        started = time.perf_counter()
        card = {
            "epoch": epoch + 1,
            "val": metrics,
            "train_seconds": state["seconds"],
            "raster": asdict(raster),
        }
        best = metrics["mve_m"] < state["best_mve_m"]
        if best:
            state["best_mve_m"], state["best_epoch"] = metrics["mve_m"], epoch + 1
        if main:
            if best:
                save_checkpoint(out / "best.safetensors", trained, card, half=True, panels=panels)
            save_checkpoint(out / "last.safetensors", trained, card, panels=panels)
            save_optimizer(out / "last.optimizer.safetensors", trained, optimizer, state)
            (out / "history.json").write_text(json.dumps(history, indent=1))
            print(
                f"epoch {epoch + 1}: train loss {sums[0]:.4f}, "
                f"val MVE {metrics['mve_m'] * 1e3:.2f} mm"
                + (f", MKE {metrics['mke_m'] * 1e3:.2f} mm" if "mke_m" in metrics else "")
                + f", flipped {metrics['flip_rate']:.0%}"
                + f" ({epoch_seconds:.0f} s)",
                flush=True,
            )
            write_model_card(
                out / "model_card.md",
                config,
                trained,
                train_sets,
                state,
                history,
                command,
                hardware_description(device, config.threads, runner.num_processes),
            )
        runner.wait_for_everyone()
    return state


def hardware_description(device: torch.device, threads: int, processes: int = 1) -> str:
    """One line on where training ran (``processes``: data-parallel processes, each so)."""
    if processes > 1:
        return f"{processes} data-parallel processes (accelerate), each on " + (
            hardware_description(device, threads)
        )
    if device.type == "cuda":
        return f"CUDA {torch.cuda.get_device_name(device)}"
    model = platform.processor()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        names = [line for line in cpuinfo.read_text().splitlines() if line.startswith("model name")]
        model = names[0].split(":", 1)[1].strip() if names else model
    cores = os.cpu_count()
    return (
        f"CPU {platform.machine()} {model or ''} ({cores} cores), {threads} torch thread(s), "
        f"torch {torch.__version__}"
    )


def _data_lines(data: Path, train_sets: list[DepthMeshDataset]) -> list[str]:
    """The model card's lines on the data: each dataset, its samples and who made it."""
    raster = train_sets[0].raster
    images = f"{raster.resolution}² images over {raster.extent_m} m"

    def seed(dataset: DepthMeshDataset) -> object:
        return dataset.manifest["header"]["generator"].get("seed")

    if len(train_sets) == 1:
        manifest = train_sets[0].manifest
        lines = [
            f"- data: `{data}`: {manifest['count']} samples ({manifest['splits']}), "
            f"generator seed {seed(train_sets[0])}, {images}"
        ]
    else:
        total = sum(d.manifest["count"] for d in train_sets)
        lines = [f"- data: `{data}`: {len(train_sets)} panels, {total} samples, {images}"]
        lines += [
            f"  - `{d.root.name}`: {d.manifest['count']} samples, generator seed {seed(d)}"
            for d in train_sets
        ]
    first_start: dict[str, str] = {}
    for dataset in train_sets:
        for run in dataset.manifest.get("provenance", []):
            code, started = describe(run.get("code")), run.get("started_utc", "?")
            first_start[code] = min(first_start.get(code, started), started)
    lines.append(
        "- data made by: "
        + (
            "; ".join(f"{code} from {started}" for code, started in first_start.items())
            or "not recorded in the dataset's manifest"
        )
    )
    return lines


def write_model_card(
    path: Path,
    config: TrainConfig,
    model: MeshGAT,
    train_sets: list[DepthMeshDataset],
    state: dict,
    history: list[dict],
    command: str | None,
    hardware: str | None = None,
) -> None:
    """The training half of the model card (``rtff eval-perception --card`` adds the test).

    ``hardware`` is the card's line on where training ran (default: this process's device).
    """
    parameters = sum(p.numel() for p in model.parameters())
    best = next((r for r in history if r["epoch"] == state["best_epoch"]), history[-1])
    lines = [
        "# MeshGAT checkpoint",
        "",
        "## Training",
        "",
        "- commands (a resumed run continues the one before; epochs count from the start):",
        *(
            f"  - `{c}` (from epoch {e})"
            for c, e in zip(state["commands"], state["starts"], strict=True)
        ),
        f"- seed: {config.seed}",
        *(f"- initial weights: `{config.init}`" for _ in [config.init] if config.init),
        *_data_lines(config.data, train_sets),
        f"- training code: {describe(code_version())}",
        (
            f"- serves any panel: trained on {len(train_sets)} panels"
            if len(train_sets) > 1
            else f"- template: {json.dumps(model.template_identity)}"
        ),
        f"- model: {parameters / 1e6:.2f} M parameters, config {json.dumps(asdict(model.config))}",
        f"- optimiser: Adam, learning rate {config.learning_rate:g} ({config.lr_schedule}), "
        f"batch {config.batch_size}, loss weights λ_k = {config.weights.keypoint:g}, "
        f"λ_c = {config.weights.chamfer:g}, λ_o = {config.weights.orientation:g}",
        f"- epochs run: {state['epoch']} of {config.epochs}; training time "
        f"{state['seconds'] / 60:.1f} min",
        "- hardware: "
        + (hardware or hardware_description(resolve_device(config.device), config.threads)),
        f"- best epoch (lowest validation MVE): {state['best_epoch']}: validation MVE "
        f"{best['val_mve_m'] * 1e3:.2f} mm"
        + (f", MKE {best['val_mke_m'] * 1e3:.2f} mm" if "val_mke_m" in best else "")
        + " (validation split, 0–40 % synthetic occlusion)",
        "",
        "| epoch | lr | train loss | train L_Vtx (mm) | train L_Orient | val MVE (mm) | "
        "val MKE (mm) | val flipped | s |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {r['epoch']} | {r['learning_rate']:.2e} | {r['train_loss']:.4f} | "
        f"{r['train_vertex_m'] * 1e3:.2f} | {r['train_orientation']:.3f} | "
        f"{r['val_mve_m'] * 1e3:.2f} | {r.get('val_mke_m', float('nan')) * 1e3:.2f} | "
        f"{r['val_flip_rate']:.0%} | {r['seconds']:.0f} |"
        for r in history
    ]
    path.write_text("\n".join(lines) + "\n")
