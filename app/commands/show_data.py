"""``rtff show-data``: the command line of :func:`perception.dataset_sheet.write_contact_sheet`."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.commands._arguments import check_output_file, count, index

NAME = "show-data"
ORDER = 80
HELP = "draw a contact sheet of a dataset"
DESCRIPTION = "Write a PNG of samples: depth, fabric mask and the true mesh over the depth."
EXAMPLES = """\
rtff show-data data/gat_default                       # 8 samples to dataset_samples.png
rtff show-data data/gat_default --png sheet.png --count 16 --split test
rtff show-data data/gat_default --augment --seed 2    # as the training draws them
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtff show-data``."""
    parser.add_argument("root", type=Path, help="dataset directory")
    parser.add_argument(
        "--png",
        type=Path,
        default=Path("dataset_samples.png"),
        metavar="PATH",
        help="the picture to write",
    )
    parser.add_argument("--count", type=count, default=8, help="samples to draw")
    parser.add_argument(
        "--split",
        default="all",
        choices=("train", "val", "test", "all"),
        help="the split to draw from",
    )
    parser.add_argument(
        "--augment", action="store_true", help="apply the training augmentations first"
    )
    parser.add_argument("--seed", type=index, default=0, help="augmentation seed")


def run(args: argparse.Namespace) -> int:
    """Run ``rtff show-data`` from parsed arguments; prints the PNG's path."""
    from perception.dataset_sheet import write_contact_sheet

    check_output_file("--png", args.png)
    print(write_contact_sheet(args.root, args.png, args.count, args.split, args.augment, args.seed))
    return 0
