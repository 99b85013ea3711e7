"""``rtff train-mact``: the command line of :func:`control.policies.mact.training.train_mact`.

Every flag is a shortcut for a key of :class:`control.policies.mact.training.MACTTrainConfig`
(the policy's keys under ``policy.``, LeRobot's ``MACTConfig``), which can also come from
``--config FILE`` and ``--set key=value``; parsing does not import torch or LeRobot.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from app.commands._arguments import (
    add_no_progress,
    add_timeout,
    check_output_folder,
    count,
    index,
    positive,
)

NAME = "train-mact"
ORDER = 95
HELP = "train the MACT coarse policy on recorded demonstrations"
DESCRIPTION = (
    "LeRobot's MACT policy type on a dataset of rtff collect-demos: L1 on the action chunk + KL, "
    "validation on held-out episodes, best/last checkpoints in LeRobot's pretrained layout, a "
    "model card, resume."
)
EXAMPLES = """\
rtff train-mact --data data/demos --out runs/mact                    # the CPU configuration
rtff train-mact --data data/demos --out runs/mact --steps 8000 --resume   # 4000 more steps
rtff train-mact --data data/demos --out runs/mact_ii --ablation no-mesh
rtff train-mact --data data/demos_full --out runs/mact_paper --paper --device cuda
rtff train-mact --data data/demos --out runs/mact --set policy.n_encoder_layers=2
"""

ABLATIONS = {
    "none": (),
    "no-mesh": (("policy.use_mesh_tokens", False),),
    "segmented-depth": (("policy.use_mesh_tokens", False), ("policy.use_segmented_depth", True)),
}
"""``--ablation``: the method's (ii) without ``V̂`` and ``E_t``, (iii) with ``D^SEG`` instead."""

SHORTCUTS = {
    "data": "data",
    "out": "out",
    "steps": "steps",
    "batch_size": "batch_size",
    "lr": "policy.optimizer_lr",
    "chunk": "policy.chunk_size",
    "d_model": "policy.d_model",
    "mesh_tokens": "policy.mesh_tokens",
    "validation_episodes": "validation_episodes",
    "validate_every": "validate_every",
    "seed": "seed",
    "threads": "threads",
    "workers": "workers",
    "device": "device",
}
"""Flag -> key of :class:`control.policies.mact.training.MACTTrainConfig` it stands for."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtff train-mact``; each names the key of the training config it sets."""
    from app.config_files import add_config_arguments

    add_config_arguments(parser)
    parser.add_argument(
        "--data", type=Path, metavar="DIR", help="data: demonstration dataset (required)"
    )
    parser.add_argument("--out", type=Path, metavar="DIR", help="out: output directory (required)")
    parser.add_argument("--steps", type=count, help="steps: in total (default: 4000)")
    parser.add_argument("--batch-size", type=count, help="batch_size (default: 8)")
    parser.add_argument(
        "--lr", type=positive, help="policy.optimizer_lr: AdamW's learning rate (default: 1e-4)"
    )
    parser.add_argument(
        "--chunk", type=count, help="policy.chunk_size: N_h, actions per forward (default: 20)"
    )
    parser.add_argument("--d-model", type=count, help="policy.d_model (default: 128)")
    parser.add_argument(
        "--mesh-tokens",
        type=count,
        help="policy.mesh_tokens: tokens per mesh input, pooled from all vertices (default: 64)",
    )
    parser.add_argument(
        "--paper",
        action="store_true",
        help="policy.type=mact_paper: the method's layout (every vertex a token, d_model 512, "
        "N_h 100), a GPU configuration",
    )
    parser.add_argument(
        "--ablation",
        choices=tuple(ABLATIONS),
        default="none",
        help="no-mesh: without V̂ and E_t (ii); segmented-depth: with D^SEG instead (iii)",
    )
    parser.add_argument(
        "--validation-episodes",
        type=count,
        help="validation_episodes: the last episodes, held out (default: 5)",
    )
    parser.add_argument(
        "--validate-every",
        type=count,
        help="validate_every: steps between validations and checkpoints (default: 250)",
    )
    parser.add_argument(
        "--include-failed",
        action="store_true",
        help="include_failed: also train on demonstrations that missed the handoff",
    )
    parser.add_argument("--seed", type=index, help="seed (default: 0)")
    parser.add_argument("--threads", type=count, help="threads: torch CPU threads (default: 2)")
    parser.add_argument(
        "--workers", type=index, help="workers: DataLoader worker processes (default: 0)"
    )
    parser.add_argument(
        "--device",
        choices=("auto", "cpu", "cuda"),
        help="device: auto is CUDA when torch sees one, else the CPU (default: auto)",
    )
    add_timeout(
        parser,
        "max_minutes: wall-time budget in seconds; training stops at the first validation past "
        "it (default: none)",
    )
    parser.add_argument("--resume", action="store_true", help="continue from out/last")
    add_no_progress(parser, "the progress bar")


def config_of(args: argparse.Namespace):
    """The :class:`~control.policies.mact.training.MACTTrainConfig` of the arguments."""
    from app.config_files import config_from_arguments, flag_names, given_flags
    from control.policies.mact.training import MACTTrainConfig

    shortcuts = []
    if args.paper:
        shortcuts.append(("policy.type", "mact_paper"))
    shortcuts += [*ABLATIONS[args.ablation], *given_flags(args, SHORTCUTS)]
    if args.timeout is not None:
        shortcuts.append(("max_minutes", args.timeout / 60.0))
    for flag, key in (("include_failed", "include_failed"), ("resume", "resume")):
        if getattr(args, flag):
            shortcuts.append((key, True))
    if args.no_progress:
        shortcuts.append(("progress", False))
    flags = {**flag_names(SHORTCUTS), "max_minutes": "--timeout"}
    return config_from_arguments(args, shortcuts, root=MACTTrainConfig, packaged=None, flags=flags)


def run(args: argparse.Namespace) -> int:
    """Run ``rtff train-mact`` from parsed arguments."""
    from control.policies.mact.training import train_mact

    config = config_of(args)
    if config.data is None or config.out is None:
        raise ValueError("rtff train-mact needs --data DIR and --out DIR")
    check_output_folder("--out", config.out)
    command = "rtff " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    state = train_mact(config, command=command)
    best = config.out / "best" / "pretrained_model"
    print(
        f"best validation L1 {state['best_loss']:.4f} at step {state['best_step']}; "
        f"run it with: rtff run --coarse mact --set coarse.checkpoint={best}"
    )
    return 0
