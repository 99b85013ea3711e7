"""``rtff eval-perception``: the command line of :mod:`perception.gat.evaluation`.

Every flag is a shortcut for a key of :class:`perception.gat.evaluation.EvalConfig`, which can
also come from ``--config FILE`` and ``--set key=value``; the defaults named in the help are the
config's (a test keeps them equal), and parsing does not import torch.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from app.commands._arguments import check_output_folder, count, fraction, index

NAME = "eval-perception"
ORDER = 100
HELP = "MVE/MKE under occlusion and Chamfer before/after refinement on the test split"
DESCRIPTION = (
    "Evaluate a MeshGAT checkpoint on the held-out test split at controlled occlusion levels; "
    "writes a table, JSON and a plot."
)
EXAMPLES = """\
rtff eval-perception --data data/gat_default --checkpoint runs/gat/best.safetensors
rtff eval-perception --data data/gat_default \\
    --checkpoint perception/checkpoints/gat_default.safetensors --out runs/eval_perception \\
    --card perception/checkpoints/gat_default.md   # add the table to the model card
rtff eval-perception --data data/gat_default --checkpoint best.safetensors --levels 0 0.3 \\
    --max-samples 20 --refine-steps 0
"""
OCCLUSION_LEVELS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
"""The default of ``--levels``: :data:`perception.gat.evaluation.OCCLUSION_LEVELS`."""


SHORTCUTS = {
    "data": "data",
    "checkpoint": "checkpoint",
    "out": "out",
    "levels": "levels",
    "seed": "seed",
    "max_samples": "max_samples",
    "refine_steps": "refine.steps",
    "threads": "threads",
    "split": "split",
}
"""Flag -> key of :class:`perception.gat.evaluation.EvalConfig` it stands for."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtff eval-perception``; each names the key of the config it sets."""
    from app.config_files import add_config_arguments

    add_config_arguments(parser)
    parser.add_argument(
        "--data", type=Path, metavar="DIR", help="data: dataset directory (required)"
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        metavar="PATH",
        help="checkpoint: MeshGAT .safetensors (required)",
    )
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help="out: output folder (default: eval_perception)"
    )
    parser.add_argument(
        "--levels",
        type=fraction,
        nargs="+",
        help="levels: occluded fractions (default: "
        + " ".join(f"{level:g}" for level in OCCLUSION_LEVELS)
        + ")",
    )
    parser.add_argument(
        "--split",
        choices=("test", "all"),
        help="split: test (default), or all for a dataset of a panel the checkpoint never saw",
    )
    parser.add_argument("--seed", type=index, help="seed: of the occluders (default: 0)")
    parser.add_argument("--max-samples", type=count, help="max_samples: only the first test ones")
    parser.add_argument("--refine-steps", type=index, help="refine.steps: Adam steps (default: 5)")
    parser.add_argument("--threads", type=count, help="threads: torch threads (default: 2)")
    parser.add_argument(
        "--card", type=Path, metavar="PATH", help="a model card (.md) to add the results to"
    )


def config_of(args: argparse.Namespace):
    """The :class:`~perception.gat.evaluation.EvalConfig` of ``--config``, flags and ``--set``."""
    from app.config_files import config_from_arguments, flag_names, given_flags
    from perception.gat.evaluation import EvalConfig

    return config_from_arguments(
        args,
        given_flags(args, SHORTCUTS),
        root=EvalConfig,
        packaged=None,
        flags=flag_names(SHORTCUTS),
    )


def run(args: argparse.Namespace) -> int:
    """Run ``rtff eval-perception`` from parsed arguments."""
    from perception.gat.evaluation import results_table, run_evaluation

    config = config_of(args)
    check_output_folder("--out", config.out)
    results = run_evaluation(config, args.card)
    print(results_table(results))
    print(f"written to {config.out}")
    return 0
