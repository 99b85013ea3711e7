"""``rtff train-gat``: the command line of :func:`perception.gat.training.train`.

The flags' defaults are those of :class:`perception.gat.training.TrainConfig` and
:class:`perception.gat.MeshGATConfig`, written out here (a test keeps them equal) so that
parsing does not import torch.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import replace
from pathlib import Path

NAME = "train-gat"
ORDER = 90
HELP = "train the MeshGAT mesh predictor on a generated dataset"
DESCRIPTION = (
    "L_Vtx + λ_k L_Key + λ_c L_Cham with the dataset's augmentations, validation every epoch, "
    "best/last safetensors checkpoints, a model card, resume."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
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


def run(args: argparse.Namespace) -> int:
    """Run ``rtff train-gat`` from parsed arguments."""
    from perception.gat import MeshGATConfig
    from perception.gat.losses import LossWeights
    from perception.gat.training import TrainConfig, train

    model = replace(
        MeshGATConfig(),
        encoder_width=args.encoder_width,
        hidden=args.hidden,
        heads=args.heads,
        layers=args.layers,
        iterations=args.iterations,
    )
    config = TrainConfig(
        data=args.data,
        out=args.out,
        epochs=args.epochs,
        batch_size=args.batch_size,
        learning_rate=args.lr,
        lr_schedule=args.lr_schedule,
        weights=LossWeights(args.lambda_key, args.lambda_cham, args.lambda_orientation),
        seed=args.seed,
        threads=args.threads,
        device=args.device,
        max_minutes=args.max_minutes,
        resume=args.resume,
        model=model,
        progress=not args.no_progress,
    )
    command = "rtff " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    state = train(config, command=command)
    print(f"best validation MVE {state['best_mve_m'] * 1e3:.2f} mm at epoch {state['best_epoch']}")
    return 0
