"""``rtff eval-perception``: the command line of :mod:`perception.gat.evaluation`.

The flags' defaults are those of :class:`perception.gat.evaluation.EvalConfig`, written out here
(a test keeps them equal) so that parsing does not import torch.
"""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "eval-perception"
ORDER = 100
HELP = "MVE/MKE under occlusion and Chamfer before/after refinement on the test split"
DESCRIPTION = (
    "Evaluate a MeshGAT checkpoint on the held-out test split at controlled occlusion levels; "
    "writes a table, JSON and a plot."
)
OCCLUSION_LEVELS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
"""The default of ``--levels``: :data:`perception.gat.evaluation.OCCLUSION_LEVELS`."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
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


def run(args: argparse.Namespace) -> int:
    """Run ``rtff eval-perception`` from parsed arguments."""
    from perception.gat.evaluation import EvalConfig, results_table, run_evaluation
    from perception.refine import RefineConfig

    config = EvalConfig(
        data=args.data,
        checkpoint=args.checkpoint,
        out=args.out,
        levels=tuple(args.levels),
        seed=args.seed,
        refine=RefineConfig(steps=args.refine_steps),
        max_samples=args.max_samples,
        threads=args.threads,
    )
    results = run_evaluation(config, args.card)
    print(results_table(results))
    print(f"written to {config.out}")
    return 0
