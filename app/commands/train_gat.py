"""``rtff train-gat``: the command line of :func:`perception.gat.training.train`.

Every flag is a shortcut for a key of :class:`perception.gat.training.TrainConfig`, which can
also come from ``--config FILE`` and ``--set key=value``; the defaults named in the help are the
config's (a test keeps them equal), and parsing does not import torch.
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
    non_negative,
    positive,
)

NAME = "train-gat"
ORDER = 90
HELP = "train the MeshGAT mesh predictor on a generated dataset"
DESCRIPTION = (
    "L_Vtx + λ_k L_Key + λ_c L_Cham with the dataset's augmentations, validation every epoch, "
    "best/last safetensors checkpoints, a model card, resume."
)
EXAMPLES = """\
rtff train-gat --data data/gat_default --out runs/gat --epochs 50
rtff train-gat --data data/gat_default --out runs/gat --epochs 80 --resume   # 30 more epochs
rtff train-gat --data data/big --out runs/gat_big --device cuda --timeout 7200
rtff train-gat --config train.yaml --set model.heads=8
rtff train-gat --data data/big --out runs/gat_big --accelerate   # through accelerate, 1 process
rtff train-gat --data data/panels --out runs/gat_any \\
    --init perception/checkpoints/gat_default.safetensors   # one model for any panel
rtff train-gat --data data/my_panel --out runs/my_panel \\
    --init perception/checkpoints/gat_any.safetensors       # fine-tuned for one new panel
rtff train-gat --template my_sleeve.dxf --data data/my_sleeve --out runs/my_sleeve  # all in one
"""


SHORTCUTS = {
    "data": "data",
    "out": "out",
    "init": "init",
    "epochs": "epochs",
    "batch_size": "batch_size",
    "lr": "learning_rate",
    "lr_schedule": "lr_schedule",
    "lambda_key": "weights.keypoint",
    "lambda_cham": "weights.chamfer",
    "lambda_orientation": "weights.orientation",
    "seed": "seed",
    "threads": "threads",
    "device": "device",
    "encoder_width": "model.encoder_width",
    "hidden": "model.hidden",
    "heads": "model.heads",
    "layers": "model.layers",
    "iterations": "model.iterations",
}
"""Flag -> key of :class:`perception.gat.training.TrainConfig` it stands for."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtff train-gat``; each names the key of the training config it sets."""
    from app.config_files import add_config_arguments

    add_config_arguments(parser)
    parser.add_argument(
        "--data",
        type=Path,
        metavar="DIR",
        help="data: dataset directory, or a folder of datasets of several panels (rtff "
        "generate-data --random-panels): the model then serves any panel (required)",
    )
    parser.add_argument(
        "--init",
        type=Path,
        metavar="CHECKPOINT",
        help="init: start from this checkpoint's weights and model config, whatever panel it "
        "was trained for; without it, random weights",
    )
    parser.add_argument("--out", type=Path, metavar="DIR", help="out: output directory (required)")
    parser.add_argument(
        "--template",
        type=Path,
        help="fine-tune for this panel outline (.dxf or .json): generate --samples of it into "
        "--data first unless a complete dataset is there, and start from the shipped any-panel "
        "checkpoint unless --init names another",
    )
    parser.add_argument("--piece", help="the piece of an AAMA / ASTM pattern --template")
    parser.add_argument("--size", help="that piece's size")
    parser.add_argument(
        "--samples",
        type=count,
        default=500,
        help="--template: samples to generate of the panel (default: 500)",
    )
    parser.add_argument("--epochs", type=count, help="epochs: in total (default: 50)")
    parser.add_argument("--batch-size", type=count, help="batch_size (default: 16)")
    parser.add_argument(
        "--lr", type=positive, help="learning_rate: Adam's (peak) learning rate (default: 1e-4)"
    )
    parser.add_argument(
        "--lr-schedule",
        choices=("constant", "cosine"),
        help="lr_schedule: constant, or cosine decay to 1 %% over the epochs (default: constant)",
    )
    parser.add_argument("--lambda-key", type=non_negative, help="weights.keypoint λ_k (default: 1)")
    parser.add_argument(
        "--lambda-cham", type=non_negative, help="weights.chamfer λ_c (default: 0.5)"
    )
    parser.add_argument(
        "--lambda-orientation",
        type=non_negative,
        help="weights.orientation λ_o of the orientation classifier's cross-entropy (default: 1)",
    )
    parser.add_argument("--seed", type=index, help="seed (default: 0)")
    parser.add_argument("--threads", type=count, help="threads: torch CPU threads (default: 2)")
    parser.add_argument(
        "--device",
        choices=("auto", "cpu", "cuda"),
        help="device: auto is CUDA when torch sees one, else the CPU (default: auto)",
    )
    add_timeout(
        parser,
        "max_minutes: wall-time budget in seconds; no epoch starts that would end past it "
        "(default: none)",
    )
    parser.add_argument("--encoder-width", type=count, help="model.encoder_width (default: 16)")
    parser.add_argument(
        "--hidden", type=count, help="model.hidden: channels per head (default: 16)"
    )
    parser.add_argument("--heads", type=count, help="model.heads: attention heads (default: 4)")
    parser.add_argument(
        "--layers", type=count, help="model.layers: GATv2 layers per round (default: 3)"
    )
    parser.add_argument(
        "--iterations", type=count, help="model.iterations: prediction rounds (default: 2)"
    )
    parser.add_argument("--resume", action="store_true", help="continue from out/last.safetensors")
    parser.add_argument(
        "--accelerate",
        action="store_true",
        help="accelerate: train through Hugging Face accelerate, data-parallel over the processes "
        "of `accelerate launch --multi_gpu --num_processes N -m app.cli train-gat --accelerate "
        "...` (--batch-size on each); one process trains the same model as without it",
    )
    add_no_progress(parser, "the progress bars")


def config_of(args: argparse.Namespace):
    """The :class:`perception.gat.training.TrainConfig` of ``--config``, the flags and ``--set``.

    Raises:
        ValueError: ``data`` or ``out`` is given neither by a flag nor by the config.
    """
    from app.config_files import config_from_arguments, flag_names, given_flags
    from perception.gat.training import TrainConfig

    shortcuts = given_flags(args, SHORTCUTS)
    if args.timeout is not None:
        shortcuts.append(("max_minutes", args.timeout / 60.0))
    if args.resume:
        shortcuts.append(("resume", True))
    if args.no_progress:
        shortcuts.append(("progress", False))
    if args.accelerate:
        shortcuts.append(("accelerate", True))
    flags = {**flag_names(SHORTCUTS), "max_minutes": "--timeout"}
    return config_from_arguments(args, shortcuts, root=TrainConfig, packaged=None, flags=flags)


def run(args: argparse.Namespace) -> int:
    """Run ``rtff train-gat`` from parsed arguments."""
    from perception.gat.data_parallel import is_main_launched_process
    from perception.gat.training import train

    config = config_of(args)
    check_output_folder("--out", config.out)
    if args.template is not None:
        config = _prepare_panel(args, config)
    elif args.piece is not None or args.size is not None:
        raise ValueError("--piece and --size choose a piece of a pattern file: pass --template")
    command = "rtff " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    state = train(config, command=command)
    if is_main_launched_process():
        print(
            f"best validation MVE {state['best_mve_m'] * 1e3:.2f} mm at epoch {state['best_epoch']}"
        )
    return 0


def _prepare_panel(args: argparse.Namespace, config):
    """``--template``: the panel's dataset in ``--data`` (made if missing) and the initial weights.

    Returns:
        The training config, with ``init`` the shipped any-panel checkpoint unless one was given.

    Raises:
        ValueError: ``--data`` holds a dataset of another panel, or no any-panel checkpoint is
            shipped and ``--init`` names none.
    """
    import os
    from dataclasses import replace

    from app.config import SHIPPED_ANY_PANEL_CHECKPOINT
    from app.synthetic_data import GenerateDataConfig, generate_data
    from perception.datasets import DatasetFormatError, DepthMeshDataset, read_manifest
    from perception.gat.training import check_dataset_template
    from perception.template import TemplateMesh

    template = TemplateMesh.load(args.template, piece=args.piece, size=args.size)
    try:
        complete = read_manifest(config.data)["complete"]
    except DatasetFormatError:
        complete = False
    if not complete:
        workers = os.cpu_count() or 1
        print(
            f"generating {args.samples} samples of {template.name} in {config.data} "
            f"({workers} workers)",
            flush=True,
        )
        generation = GenerateDataConfig(count=args.samples, workers=workers)
        generate_data(config.data, generation, template, progress=config.progress)
    check_dataset_template(DepthMeshDataset(config.data, "train"), template)
    init = config.init
    if init is None:
        if not SHIPPED_ANY_PANEL_CHECKPOINT.is_file():
            raise ValueError(
                f"no {SHIPPED_ANY_PANEL_CHECKPOINT} to start from: pass --init CHECKPOINT"
            )
        init = SHIPPED_ANY_PANEL_CHECKPOINT
    return replace(config, init=init)
