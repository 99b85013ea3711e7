"""Training of MACT on demonstration datasets (``rtff train-mact``), built from LeRobot's parts.

The policy, its processors, its optimiser preset and the checkpoint layout are LeRobot's
(``make_policy``, ``make_pre_post_processors``, ``save_training_state``), so what this writes is
what ``lerobot-train`` writes and LeRobot's tools read. What it adds over ``lerobot-train``:
validation on held-out episodes, the best checkpoint by that validation loss, demonstrations
that did not reach the handoff left out, a progress bar, a time budget and a model card.

Outputs in ``out``:

- ``last/pretrained_model/`` and ``last/training_state/``: the latest weights, processors and the
  optimiser and RNG states (``resume`` continues from them);
- ``best/pretrained_model/``: the weights with the lowest validation loss, stored as float16;
  a coarse policy loads this directory (``coarse.checkpoint``);
- ``history.json``: one record per validation;
- ``model_card.md`` (also inside ``best/pretrained_model/``): command, data, code, hardware,
  time and the validation curve.

Validation runs the policy in eval mode (the style variable z at its prior mean, as deployed) on
every frame of the held-out episodes and reports the L1 error of the predicted action chunk in
normalised units.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from lerobot.configs.policies import PreTrainedConfig
from torch.utils.data import DataLoader, Dataset

from control.policies.mact import processor_mact  # noqa: F401  registers MACT's processor steps
from control.policies.mact.configuration_mact import MACTConfig
from control.policies.mact.features import ACTION
from control.policies.mact.network_mact import ACTION_IS_PAD
from perception.gat.training import hardware_description, resolve_device
from perception.provenance import code_version, describe

REPO_ID = "local/rtff_demos"
"""The repo id a local demonstration dataset is opened with (never pushed)."""

EPISODES_FILE = Path("meta") / "rtff_episodes.jsonl"
"""Per-episode metadata that ``rtff collect-demos`` writes into the dataset."""


@dataclass(frozen=True)
class MACTTrainConfig:
    """What ``rtff train-mact`` does.

    Attributes:
        data: the demonstration dataset's directory (``rtff collect-demos --out``); required
            by :func:`train_mact`.
        out: where checkpoints, history and the model card go; required by :func:`train_mact`.
        steps: optimiser steps in total (counting those of a resumed run).
        batch_size: frames per step.
        validation_episodes: episodes held out for validation (the last ones by index).
        validate_every: steps between validations (and checkpoints).
        include_failed: also train on demonstrations that never reached the handoff.
        seed: seed of the weights and the shuffling.
        threads: torch CPU threads.
        workers: DataLoader worker processes (0: load in the training process).
        device: ``"auto"`` (CUDA when present), ``"cpu"`` or ``"cuda"``.
        max_minutes: stop at the first validation past this wall time (None: no limit).
        resume: continue from ``out/last``.
        policy: the policy's architecture and optimiser (LeRobot's ``MACTConfig``).
        progress: show a progress bar.
    """

    data: Path | None = None
    out: Path | None = None
    steps: int = 4000
    batch_size: int = 8
    validation_episodes: int = 5
    validate_every: int = 250
    include_failed: bool = False
    seed: int = 0
    threads: int = 2
    workers: int = 0
    device: str = "auto"
    max_minutes: float | None = None
    resume: bool = False
    policy: PreTrainedConfig = field(default_factory=MACTConfig)
    progress: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.policy, MACTConfig):
            raise ValueError(
                f"policy.type must be a MACT configuration (mact, mact_paper), got "
                f"{type(self.policy).__name__}"
            )
        for name in ("steps", "batch_size", "validation_episodes", "validate_every", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.workers < 0:
            raise ValueError(f"workers must be >= 0, got {self.workers}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {self.device!r}")
        if self.max_minutes is not None and not self.max_minutes > 0.0:
            raise ValueError(f"max_minutes must be > 0, got {self.max_minutes}")


def split_episodes(
    root: Path, episodes: int, validation: int, include_failed: bool
) -> tuple[list[int], list[int]]:
    """Training and validation episode indices of a dataset of ``episodes`` episodes.

    Episodes that did not reach the handoff (``success`` false in the recorder's metadata) are
    left out unless ``include_failed``; the last ``validation`` of the rest are held out.

    Raises:
        ValueError: fewer than ``validation + 1`` episodes remain.
    """
    kept = list(range(episodes))
    path = Path(root) / EPISODES_FILE
    if path.is_file() and not include_failed:
        records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        failed = {r["episode_index"] for r in records if not r.get("success", True)}
        kept = [i for i in kept if i not in failed]
    if len(kept) <= validation:
        raise ValueError(
            f"dataset {root} has {len(kept)} usable episodes (of {episodes}); need more than "
            f"the {validation} held out for validation"
        )
    return kept[:-validation], kept[-validation:]


def _open_datasets(config: MACTTrainConfig, policy_config: MACTConfig):
    """The dataset's metadata and its training and validation frames."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    root = Path(config.data)
    if not (root / "meta" / "info.json").is_file():
        raise ValueError(f"{root} is not a LeRobot dataset (no meta/info.json)")
    meta = LeRobotDatasetMetadata(REPO_ID, root=root)
    train, val = split_episodes(
        root, meta.total_episodes, config.validation_episodes, config.include_failed
    )
    table = LeRobotDataset(REPO_ID, root=root).hf_dataset
    keys = [key for key in meta.features if key.startswith("observation.") or key == ACTION]
    chunk = policy_config.chunk_size
    return (
        meta,
        DemonstrationFrames(table, meta, train, keys, chunk),
        DemonstrationFrames(table, meta, val, keys, chunk),
    )


class DemonstrationFrames(Dataset):
    """The frames of some episodes in memory, each with its action chunk, as LeRobot gives them.

    Item ``i`` holds the observation features of frame ``i``, ``action`` (``chunk``, 8): the
    actions of frames ``i`` to ``i + chunk - 1``, the episode's last repeated past its end, and
    ``action_is_pad`` marking those; as ``LeRobotDataset`` with the policy's delta timestamps
    returns them. LeRobot 0.4.4 formats a frame's arrays through Python lists (about 0.2 s a
    frame of this dataset) and builds the index of an episode selection the same way; the
    columns are read here once as arrays instead.

    Args:
        table: the dataset's Hugging Face table (``LeRobotDataset.hf_dataset``).
        meta: the dataset's metadata.
        episodes: the episodes whose frames this holds.
        keys: the features to hold (observations and ``action``).
        chunk: the action chunk's length.
    """

    def __init__(self, table, meta, episodes: list[int], keys: list[str], chunk: int) -> None:
        bounds = meta.episodes.select_columns(["dataset_from_index", "dataset_to_index"])
        table = table.with_format("numpy", columns=keys)
        parts: dict[str, list] = {key: [] for key in keys}
        self.starts, self.ends, offset = [], [], 0
        for episode in episodes:
            first, last = bounds[episode]["dataset_from_index"], bounds[episode]["dataset_to_index"]
            rows = table[first:last]
            for key in keys:
                parts[key].append(rows[key])
            self.starts.append(offset)
            offset += last - first
            self.ends.append(offset)
        self.arrays = {key: torch.from_numpy(np.concatenate(parts[key])) for key in keys}
        self.episode_end = torch.zeros(offset, dtype=torch.long)
        for start, end in zip(self.starts, self.ends, strict=True):
            self.episode_end[start:end] = end
        self.chunk = chunk
        self.num_episodes, self.num_frames = len(episodes), offset

    def __len__(self) -> int:
        return self.num_frames

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        steps = index + torch.arange(self.chunk)
        last = self.episode_end[index] - 1
        item = {key: value[index] for key, value in self.arrays.items() if key != ACTION}
        item[ACTION] = self.arrays[ACTION][torch.clamp(steps, max=last)]
        item[ACTION_IS_PAD] = steps > last
        item["index"] = torch.tensor(index)
        return item


def _save(directory: Path, policy, preprocessor, postprocessor, half: bool = False) -> None:
    """Write a pretrained directory atomically (LeRobot's layout); ``half``: float16 weights."""
    temporary = directory.with_name(f".{directory.name}.tmp")
    shutil.rmtree(temporary, ignore_errors=True)
    policy.save_pretrained(temporary)
    preprocessor.save_pretrained(temporary)
    postprocessor.save_pretrained(temporary)
    if half:
        halve_weights(temporary)
    shutil.rmtree(directory, ignore_errors=True)
    temporary.replace(directory)


def halve_weights(directory: Path) -> None:
    """Store a pretrained directory's floating-point weights as float16 (half the file).

    ``from_pretrained`` copies them into the float32 model, so a policy loaded from it runs as
    before, on weights rounded to float16.
    """
    from safetensors.torch import load_file, save_file

    path = Path(directory) / "model.safetensors"
    weights = load_file(str(path))
    save_file({k: v.half() if v.is_floating_point() else v for k, v in weights.items()}, str(path))


@torch.no_grad()
def validation_loss(policy, preprocessor, loader: DataLoader) -> float:
    """Mean L1 error of the predicted action chunks (eval mode) over a loader."""
    policy.eval()
    total, frames = 0.0, 0
    for batch in loader:
        loss, _ = policy.forward(preprocessor(batch))
        size = len(batch["index"])
        total += float(loss) * size
        frames += size
    policy.train()
    return total / max(frames, 1)


def _batches(loader: DataLoader):
    """The loader's batches, epoch after epoch."""
    while True:
        yield from loader


def train_mact(config: MACTTrainConfig, command: str | None = None) -> dict:
    """Train (or resume) MACT and write the outputs; returns the final training state.

    Args:
        config: what to do.
        command: the command line recorded in the model card.

    Raises:
        ValueError: the dataset is missing, too small, or ``resume`` finds no usable run.
    """
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.train_utils import load_training_state, save_training_state
    from tqdm import tqdm

    for name in ("data", "out"):
        if getattr(config, name) is None:
            raise ValueError(f"{name} must name a directory (--{name})")
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    device = resolve_device(config.device)
    policy_config = config.policy
    policy_config.device = device.type
    meta, train_set, val_set = _open_datasets(config, policy_config)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    state = {"step": 0, "best_loss": math.inf, "best_step": None, "seconds": 0.0}
    history: list[dict] = []
    if config.resume:
        last = out / "last"
        if not (last / "pretrained_model" / "config.json").is_file():
            raise ValueError(f"cannot resume: {last / 'pretrained_model'} is missing")
        policy_config.pretrained_path = str(last / "pretrained_model")
        state = json.loads((out / "state.json").read_text())
        history = json.loads((out / "history.json").read_text())
    policy = make_policy(policy_config, ds_meta=meta)
    preprocessor, postprocessor = make_pre_post_processors(
        policy_config,
        pretrained_path=policy_config.pretrained_path,
        dataset_stats=meta.stats,
        preprocessor_overrides={"device_processor": {"device": device.type}},
    )
    optimizer = policy_config.get_optimizer_preset().build(policy.get_optim_params())
    clip = policy_config.get_optimizer_preset().grad_clip_norm
    if config.resume:
        step, optimizer, _ = load_training_state(out / "last", optimizer, None)
        state["step"] = step
    state["commands"] = [*state.get("commands", []), command or "rtff train-mact"]
    state["starts"] = [*state.get("starts", []), state["step"]]
    generator = torch.Generator().manual_seed(config.seed + 7919 * state["step"])
    loader = DataLoader(
        train_set,
        batch_size=config.batch_size,
        shuffle=True,
        drop_last=True,
        generator=generator,
        num_workers=config.workers,
        persistent_workers=config.workers > 0,
    )
    val_loader = DataLoader(val_set, batch_size=config.batch_size, num_workers=config.workers)
    batches = _batches(loader)
    started = time.perf_counter()
    bar = tqdm(
        total=config.steps, initial=state["step"], desc="train-mact", disable=not config.progress
    )
    policy.train()
    running = []
    while state["step"] < config.steps:
        loss, terms = policy.forward(preprocessor(next(batches)))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), clip)
        optimizer.step()
        state["step"] += 1
        running.append(float(loss.detach()))
        bar.update(1)
        bar.set_postfix(loss=f"{running[-1]:.4f}")
        if state["step"] % config.validate_every and state["step"] < config.steps:
            continue
        val = validation_loss(policy, preprocessor, val_loader)
        state["seconds"] += time.perf_counter() - started
        started = time.perf_counter()
        record = {
            "step": state["step"],
            "train_loss": sum(running) / len(running),
            **{f"train_{k}": float(v) for k, v in terms.items() if isinstance(v, int | float)},
            "val_l1": val,
            "seconds": state["seconds"],
        }
        running = []
        history.append(record)
        bar.write(
            f"step {state['step']}: train loss {record['train_loss']:.4f}, val L1 {val:.4f} "
            f"({state['seconds'] / 60:.1f} min)"
        )
        if val < state["best_loss"]:
            state["best_loss"], state["best_step"] = val, state["step"]
            _save(out / "best" / "pretrained_model", policy, preprocessor, postprocessor, half=True)
        _save(out / "last" / "pretrained_model", policy, preprocessor, postprocessor)
        save_training_state(out / "last", state["step"], optimizer, None)
        (out / "state.json").write_text(json.dumps(state, indent=1))
        (out / "history.json").write_text(json.dumps(history, indent=1))
        card = model_card(config, policy, meta, train_set, val_set, state, history, device)
        (out / "model_card.md").write_text(card)
        (out / "best" / "pretrained_model" / "model_card.md").write_text(card)
        if config.max_minutes and state["seconds"] > 60.0 * config.max_minutes:
            break
    bar.close()
    return state


def model_card(
    config: MACTTrainConfig,
    policy,
    meta,
    train_set,
    val_set,
    state: dict,
    history: list[dict],
    device: torch.device,
) -> str:
    """The model card of a training run (markdown)."""
    parameters = sum(p.numel() for p in policy.parameters())
    best = next((r for r in history if r["step"] == state["best_step"]), history[-1])
    architecture = {
        key: value
        for key, value in asdict(policy.config).items()
        if key not in ("input_features", "output_features", "normalization_mapping")
    }
    lines = [
        "# MACT checkpoint",
        "",
        "## Training",
        "",
        "- commands (a resumed run continues the one before; steps count from the start):",
        *(
            f"  - `{c}` (from step {s})"
            for c, s in zip(state["commands"], state["starts"], strict=True)
        ),
        f"- seed: {config.seed}",
        f"- data: `{config.data}`: {meta.total_episodes} episodes, {meta.total_frames} frames at "
        f"{meta.fps} Hz; trained on {train_set.num_episodes} episodes ({train_set.num_frames} "
        f"frames), validated on {val_set.num_episodes} ({val_set.num_frames} frames)"
        + ("" if config.include_failed else "; demonstrations that missed the handoff left out"),
        f"- training code: {describe(code_version())}",
        f"- model: {parameters / 1e6:.2f} M parameters, config {json.dumps(architecture)}",
        f"- batch {config.batch_size}; steps run: {state['step']} of {config.steps}; "
        f"training time {state['seconds'] / 60:.1f} min",
        f"- hardware: {hardware_description(device, config.threads)}",
        f"- best step (lowest validation L1): {state['best_step']}: validation L1 "
        f"{best['val_l1']:.4f} (normalised action units, eval mode)",
        "",
        "| step | train loss | val L1 | min |",
        "|---:|---:|---:|---:|",
        *(
            f"| {r['step']} | {r['train_loss']:.4f} | {r['val_l1']:.4f} | {r['seconds'] / 60:.1f} |"
            for r in history
        ),
    ]
    return "\n".join(lines) + "\n"
