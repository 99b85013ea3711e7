"""``rtff expert-trials``: the scripted expert alone on the evaluation's protocol.

The trials run in :mod:`app.evaluation.expert_trials`.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from app.evaluation.expert_trials import TrialResult

from app.commands._arguments import add_timeout, index

NAME = "expert-trials"
ORDER = 110
HELP = "the scripted expert alone on the 20-episode protocol"
DESCRIPTION = (
    "4 neckline orientations x 5 wrinkle seeds with 20 pre-sampled targets: oracle estimate -> "
    "scripted expert -> dual-arm controller -> simulator at 20 Hz; prints when each episode "
    "first reaches the handoff condition (Φ >= 0.95, ‖ē‖ <= 0.05 m)."
)
EXAMPLES = """\
rtff expert-trials                          # all 20 trials, up to 90 s of sim time each
rtff expert-trials --episodes 3 13 --timeout 30 --primitives
rtff expert-trials --target-seed 1          # another draw of the 20 targets
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``rtff expert-trials`` options."""
    from app.config_files import add_config_arguments

    add_config_arguments(parser)
    parser.add_argument(
        "--episodes",
        type=index,
        nargs="+",
        metavar="I",
        help="run only these protocol trials, 0-19 (default: all)",
    )
    add_timeout(parser, "time limit of each trial, in seconds of sim time", default=90.0)
    parser.add_argument(
        "--target-seed", type=index, default=0, help="seed of the pre-sampled targets"
    )
    parser.add_argument(
        "--primitives", action="store_true", help="list the primitives of failed trials"
    )


def run(args: argparse.Namespace) -> int:
    """Run the protocol, printing a row per trial and the summary."""
    from app.config_files import config_from_arguments
    from app.evaluation.expert_trials import (
        TABLE_HEADER,
        format_row,
        format_summary,
        run_protocol,
    )

    if args.episodes and not all(0 <= i < 20 for i in args.episodes):
        raise ValueError(f"--episodes must lie in 0..19, got {args.episodes}")
    config = config_from_arguments(args, [])
    print(TABLE_HEADER, flush=True)

    def show(result: TrialResult) -> None:
        print(format_row(result), flush=True)
        if args.primitives and not result.success:
            for label in result.primitives:
                print(f"      {label}")

    results = run_protocol(
        config, args.timeout, args.target_seed, only=args.episodes, progress=show
    )
    print(format_summary(results, config, args.timeout))
    return 0
