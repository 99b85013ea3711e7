"""The mesh predictor on the held-out test split under occlusion (``rtff eval-perception``).

For every test sample and every occlusion level (0, 10, ..., 60 % of the fabric's pixels by
default), :func:`perception.datasets.occlude` hides that fraction of ``D^SIM`` behind random
shapes (seeded by the sample and the level), and the points of ``Q^SIM`` under the hidden pixels
are dropped. The model predicts ``M̂^GAT`` from the occluded image and
:class:`~perception.refine.MeshRefiner` refines it against the visible points. Reported per
level (as in Fig. 6 of the method): the mean vertex and keypoint errors (MVE, MKE) before and
after refinement, the one-sided Chamfer distance from the visible points to the mesh before
and after refinement with its relative reduction, the fraction of images whose canonical frame
(:meth:`perception.gat.MeshGAT.canonical_yaw`) lies more than 90° from the panel's true
orientation, and, as a baseline for the learned part, the MVE of the flat template turned by the
model's yaw search alone.

Outputs in ``--out``: ``eval_perception.json``, ``eval_perception.md`` (the table) and
``eval_perception.png`` (the plot). ``--card`` adds the table to a model card.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from perception.datasets import DepthMeshDataset, dataset_template, occlude
from perception.gat import is_flipped, load_checkpoint, rigid_yaw, turn_meshes
from perception.gat.training import check_dataset_template
from perception.metrics import mean_keypoint_error, mean_vertex_error, one_sided_chamfer
from perception.refine import MeshRefiner, RefineConfig
from perception.template import TemplateMesh

CARD_HEADING = "## Evaluation (test split)"
OCCLUSION_LEVELS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
"""The default occluded fractions of the fabric's pixels."""


@dataclass(frozen=True)
class EvalConfig:
    """What ``rtff eval-perception`` measures.

    Attributes:
        data: the dataset directory.
        split: the split evaluated: ``test`` (never used for training or selection), or
            ``all`` for a dataset of a panel the model was not trained on.
        checkpoint: the MeshGAT checkpoint.
        out: where the table, the JSON and the plot go (default: ``eval_perception``).
        levels: occluded fractions of the fabric's pixels, each in [0, 1).
        seed: seed of the occluders.
        refine: the refinement settings.
        max_samples: use only the first test samples (None: all).
        batch_size: images per forward pass.
        threads: torch CPU threads.
    """

    data: Path
    checkpoint: Path
    out: Path = Path("eval_perception")
    split: str = "test"
    levels: tuple[float, ...] = OCCLUSION_LEVELS
    seed: int = 0
    refine: RefineConfig = field(default_factory=RefineConfig)
    max_samples: int | None = None
    batch_size: int = 16
    threads: int = 2

    def __post_init__(self) -> None:
        if self.split not in ("test", "all"):
            raise ValueError(f"split must be test or all, got {self.split!r}")
        if not self.levels or not all(0.0 <= level < 1.0 for level in self.levels):
            raise ValueError(f"levels must be fractions in [0, 1), got {self.levels}")
        if self.max_samples is not None and self.max_samples < 1:
            raise ValueError(f"max_samples must be >= 1, got {self.max_samples}")
        if self.batch_size < 1 or self.threads < 1:
            raise ValueError(
                f"batch_size and threads must be >= 1, got {self.batch_size}, {self.threads}"
            )


@dataclass(frozen=True)
class LevelResult:
    """Means over the test samples at one occlusion level (lengths in metres)."""

    occlusion: float
    samples: int
    mve: float
    mke: float
    mve_refined: float
    mke_refined: float
    chamfer_before: float
    chamfer_after: float
    mve_search_only: float
    flipped: float

    @property
    def chamfer_reduction(self) -> float:
        """Relative reduction of the one-sided Chamfer distance by the refinement."""
        return 1.0 - self.chamfer_after / self.chamfer_before


def evaluate_levels(config: EvalConfig, template: TemplateMesh | None = None) -> list[LevelResult]:
    """Evaluate a checkpoint on the config's split at every occlusion level.

    ``template`` defaults to the dataset's own (:func:`perception.datasets.dataset_template`).
    """
    torch.set_num_threads(config.threads)
    dataset = DepthMeshDataset(config.data, config.split)
    if len(dataset) == 0:
        raise ValueError(f"dataset {config.data} has no {config.split} samples")
    template = template or dataset_template(config.data)
    check_dataset_template(dataset, template)
    model, _ = load_checkpoint(config.checkpoint, template)
    refiner = MeshRefiner(template, config.refine)
    count = len(dataset) if config.max_samples is None else min(config.max_samples, len(dataset))
    samples = [dataset.sample(i) for i in range(count)]
    results = []
    for level_index, level in enumerate(config.levels):
        images, visible = [], []
        for sample in samples:
            rng = np.random.default_rng([config.seed, level_index, sample.index])
            image, hidden = occlude(sample.depth, level, rng)
            row, column = dataset.raster.to_pixels(sample.points)
            inside = (row >= 0) & (row < len(image)) & (column >= 0) & (column < len(image))
            keep = ~inside
            keep[inside] = ~hidden[row[inside], column[inside]]
            images.append(image)
            visible.append(sample.points[keep].astype(np.float64))
        predictions, searched, frames = _predict(model, np.stack(images), config.batch_size)
        truths = torch.as_tensor(np.stack([s.mesh for s in samples]), dtype=torch.float32)
        flipped = is_flipped(frames, rigid_yaw(model.rest, truths)).numpy()
        rows = []
        for sample, predicted, points, turned, flip in zip(
            samples, predictions, visible, searched, flipped, strict=True
        ):
            refined = refiner.refine_vertices(predicted, points) if len(points) else predicted
            rows.append(
                [
                    mean_vertex_error(predicted, sample.mesh),
                    mean_keypoint_error(predicted, sample.mesh, template),
                    mean_vertex_error(refined, sample.mesh),
                    mean_keypoint_error(refined, sample.mesh, template),
                    one_sided_chamfer(points, predicted) if len(points) else np.nan,
                    one_sided_chamfer(points, refined) if len(points) else np.nan,
                    mean_vertex_error(turned, sample.mesh),
                    float(flip),
                ]
            )
        means = np.nanmean(np.asarray(rows), axis=0)
        results.append(LevelResult(level, count, *(float(m) for m in means)))
    return results


def _predict(model, images: np.ndarray, batch_size: int):
    """Predicted meshes, their frames and the template turned by the yaw search alone.

    The frames are the canonical yaws (a tensor) the model predicted in; the turned template is the
    baseline without the learned part.
    """
    predicted, turned, frames = [], [], []
    with torch.no_grad():
        for i in range(0, len(images), batch_size):
            batch = torch.from_numpy(images[i : i + batch_size, None].astype(np.float32))
            mesh, frame = model.predict_with_frames(batch)
            predicted.append(mesh)
            frames.append(frame)
            yaw = model.initial_yaw(batch)
            turned.append(turn_meshes(model.rest.expand(len(yaw), -1, -1), yaw))
    return (
        torch.cat(predicted).double().numpy(),
        torch.cat(turned).double().numpy(),
        torch.cat(frames),
    )


def results_table(results: list[LevelResult]) -> str:
    """The results as a Markdown table (millimetres)."""
    lines = [
        "| occlusion | MVE (mm) | MKE (mm) | MVE refined (mm) | MKE refined (mm) | "
        "Chamfer before (mm) | Chamfer after (mm) | Chamfer reduction | "
        "MVE yaw search only (mm) | frame flipped |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {r.occlusion:.0%} | {r.mve * 1e3:.1f} | {r.mke * 1e3:.1f} | "
        f"{r.mve_refined * 1e3:.1f} | {r.mke_refined * 1e3:.1f} | "
        f"{r.chamfer_before * 1e3:.2f} | {r.chamfer_after * 1e3:.2f} | "
        f"{r.chamfer_reduction:.0%} | {r.mve_search_only * 1e3:.1f} | {r.flipped:.0%} |"
        for r in results
    ]
    return "\n".join(lines)


def plot_results(results: list[LevelResult], png: Path) -> Path:
    """MVE and MKE against occlusion (before and after refinement), and the Chamfer distances."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = [100 * r.occlusion for r in results]
    figure, (errors, chamfer) = plt.subplots(1, 2, figsize=(10, 4))
    for key, label, style in (
        ("mve", "MVE", "o-"),
        ("mke", "MKE", "s-"),
        ("mve_refined", "MVE refined", "o--"),
        ("mke_refined", "MKE refined", "s--"),
    ):
        errors.plot(levels, [1e3 * getattr(r, key) for r in results], style, label=label)
    errors.set_xlabel("occlusion (% of fabric pixels)")
    errors.set_ylabel("error (mm)")
    errors.set_title("Mesh prediction error under occlusion")
    errors.grid(alpha=0.3)
    errors.legend()
    width = 3.5
    chamfer.bar(
        [x - width / 2 for x in levels],
        [1e3 * r.chamfer_before for r in results],
        width,
        label="GAT",
    )
    chamfer.bar(
        [x + width / 2 for x in levels],
        [1e3 * r.chamfer_after for r in results],
        width,
        label="GAT + refinement",
    )
    chamfer.set_xlabel("occlusion (% of fabric pixels)")
    chamfer.set_ylabel("one-sided Chamfer distance (mm)")
    chamfer.set_title("Chamfer distance to the visible points")
    chamfer.legend()
    figure.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(png, dpi=120)
    plt.close(figure)
    return png


def add_to_card(card: Path, config: EvalConfig, results: list[LevelResult], seconds: float):
    """Write (or replace) the evaluation section of a model card."""
    text = card.read_text() if card.is_file() else "# MeshGAT checkpoint\n"
    text = text.split(CARD_HEADING)[0].rstrip() + "\n\n"
    text += "\n".join(
        [
            CARD_HEADING,
            "",
            f"- command: `rtff eval-perception --data {config.data} "
            f"--checkpoint {config.checkpoint} --seed {config.seed}`",
            f"- {results[0].samples} test samples of `{config.data}` (never used in training or "
            "model selection); occluders seeded per sample and level",
            f"- refinement: {json.dumps(asdict(config.refine))}",
            f"- evaluation time: {seconds:.0f} s",
            "",
            results_table(results),
            "",
        ]
    )
    card.write_text(text)


def run_evaluation(
    config: EvalConfig, card: Path | None = None, template: TemplateMesh | None = None
) -> list[LevelResult]:
    """Evaluate, write the outputs (and the card section) and return the results."""
    start = time.perf_counter()
    results = evaluate_levels(config, template)
    seconds = time.perf_counter() - start
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    payload = {
        "config": {k: str(v) for k, v in asdict(config).items()},
        "levels": [{**asdict(r), "chamfer_reduction": r.chamfer_reduction} for r in results],
        "seconds": seconds,
    }
    (out / "eval_perception.json").write_text(json.dumps(payload, indent=1))
    (out / "eval_perception.md").write_text(results_table(results) + "\n")
    plot_results(results, out / "eval_perception.png")
    if card is not None:
        add_to_card(card, config, results, seconds)
    return results
