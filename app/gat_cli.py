"""Options of ``rtff train-gat`` and ``rtff eval-perception``, without importing torch.

The commands run in :mod:`app.train_gat` and :mod:`app.eval_perception`; the defaults here are
those of :class:`perception.gat.training.TrainConfig`, :class:`perception.gat.MeshGATConfig`
and :class:`perception.gat.evaluation.EvalConfig` (a test keeps them equal), so that building
the ``rtff`` parser stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

OCCLUSION_LEVELS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtff train-gat``."""
    parser.add_argument("--data", type=Path, required=True, help="dataset directory")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--epochs", type=int, default=50, help="epochs in total (default: 50)")
    parser.add_argument("--batch-size", type=int, default=16, help="default: 16")
    parser.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate (1e-4)")
    parser.add_argument("--lr-schedule", choices=("constant", "cosine"), default="constant")
    parser.add_argument("--lambda-key", type=float, default=1.0, help="λ_k (default: 1)")
    parser.add_argument("--lambda-cham", type=float, default=0.5, help="λ_c (default: 0.5)")
    parser.add_argument(
        "--lambda-orientation",
        type=float,
        default=1.0,
        help="λ_o of the orientation classifier's cross-entropy (default: 1)",
    )
    parser.add_argument("--seed", type=int, default=0, help="default: 0")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default: 2)")
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    parser.add_argument("--max-minutes", type=float, help="wall-time budget of the training")
    parser.add_argument("--encoder-width", type=int, default=16, help="ResNet base width (16)")
    parser.add_argument("--hidden", type=int, default=16, help="channels per head (16)")
    parser.add_argument("--heads", type=int, default=4, help="attention heads (4)")
    parser.add_argument("--layers", type=int, default=3, help="GATv2 layers per round (3)")
    parser.add_argument("--iterations", type=int, default=2, help="prediction rounds (2)")
    parser.add_argument("--resume", action="store_true", help="continue from out/last.safetensors")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")


def add_eval_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtff eval-perception``."""
    parser.add_argument("--data", type=Path, required=True, help="dataset directory")
    parser.add_argument("--checkpoint", type=Path, required=True, help="MeshGAT .safetensors")
    parser.add_argument("--out", type=Path, default=Path("eval_perception"), help="output folder")
    parser.add_argument(
        "--levels",
        type=float,
        nargs="+",
        default=list(OCCLUSION_LEVELS),
        help="occluded fractions (default: 0 0.1 ... 0.6)",
    )
    parser.add_argument("--seed", type=int, default=0, help="occluder seed (default: 0)")
    parser.add_argument("--max-samples", type=int, help="only the first test samples")
    parser.add_argument("--refine-steps", type=int, default=5, help="Adam steps (default: 5)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default: 2)")
    parser.add_argument("--card", type=Path, help="model card to add the results to")
