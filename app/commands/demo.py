"""``rtff demo``: the template and the alignment metrics, no robot needed.

The demo itself is :func:`perception.metrics_demo.run_metrics_demo`.
"""

from __future__ import annotations

import argparse

from app.commands._arguments import index
from app.commands.template import add_panel_arguments, load_panel

NAME = "demo"
ORDER = 20
HELP = "template and alignment-metrics demo"
DESCRIPTION = (
    "Mesh the panel, place a random flat target, perturb a copy with a rigid offset and a "
    "wrinkle, and print every alignment metric between the two."
)
EXAMPLES = """\
rtff demo                                   # the shipped T-shirt front panel
rtff demo --seed 3 --vertices 300
rtff demo --template my_panel.dxf --units mm
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff demo``."""
    add_panel_arguments(parser, outline_required=False)
    parser.add_argument("--seed", type=index, default=0, help="random seed")


def run(args: argparse.Namespace) -> int:
    """Print the metrics of a wrinkled, offset copy of the panel against a random target."""
    from perception.metrics_demo import run_metrics_demo

    template = load_panel(args.template, args)
    print(run_metrics_demo(template, seed=args.seed))
    return 0
