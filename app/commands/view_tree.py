"""``rtff view-tree``: draw the RTFF behaviour tree without any robot or model.

The drawing is :func:`app.view_tree.draw_tree` of the resolved config's ``tree`` section
(``--config``, ``--set``, ``--no-vs`` for the w/o VS variant), so the thresholds it shows are
the ones a run with the same flags uses.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from app.commands._arguments import check_output_folder

NAME = "view-tree"
ORDER = 50
HELP = "draw the behaviour tree (text, dot, SVG/PNG with Graphviz)"
DESCRIPTION = (
    "Draw the RTFF behaviour tree of the resolved config without any robot or model: each "
    "guard with its configured thresholds, the Safety guard's condition and a legend."
)
EXAMPLES = """\
rtff view-tree --blackboard                                # each node's blackboard keys too
rtff view-tree --set tree.thresholds.flatness.enter=0.97   # draws IsFabricFlat on at Φ ≥ 0.97
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff view-tree``."""
    from app.config_files import add_config_arguments

    parser.add_argument(
        "--out", type=Path, default=Path("outputs/tree"), help="folder for the drawings"
    )
    parser.add_argument("--no-vs", action="store_true", help="the w/o VS variant")
    parser.add_argument(
        "--blackboard",
        action="store_true",
        help="list in each node of the graph the blackboard keys it reads and writes",
    )
    add_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Draw the tree, print its text drawing and the files written."""
    from app.config_files import config_from_arguments
    from app.view_tree import draw_tree

    config = config_from_arguments(args, [("tree.visual_servo", False)] if args.no_vs else [])
    check_output_folder("--out", args.out)
    drawing = draw_tree(args.out, config.tree, blackboard=args.blackboard)
    print(drawing.text)
    for kind, path in drawing.files.items():
        print(f"{kind:<4} {path}")
    if drawing.missing:
        print(drawing.missing)
    return 0
