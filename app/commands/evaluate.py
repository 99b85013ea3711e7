"""``rtff evaluate``: the method's protocol for one or more variants, with a report.

The variant's flags are shortcuts for keys of the config tree, as for ``rtff run`` (and the
estimator is ``auto`` by default, as there); the trials set the task's seed, target and start
themselves.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from app.commands._arguments import (
    add_estimator_arguments,
    add_no_progress,
    add_timeout,
    add_workers,
    check_output_folder,
    count,
    estimator_overrides,
    index,
    positive,
)

if TYPE_CHECKING:
    from app.config import RunConfig

NAME = "evaluate"
ORDER = 30
HELP = "run the method's evaluation protocol and write a report"
DESCRIPTION = (
    "20 seeded targets x (4 neckline orientations x 5 wrinkle seeds) per variant; writes "
    "results.md/.csv/.json, per-trial JSON and plots to --out."
)
EXAMPLES = """\
rtff evaluate --out runs/eval                       # the full method, 20 trials
rtff evaluate --no-vs --trials 5 --out runs/no_vs   # the ablation without visual servoing
rtff evaluate --estimator oracle --out runs/oracle  # the simulator's true mesh as the estimate
rtff evaluate --suite paper --workers 2 --out runs/paper
rtff evaluate --suite paper --executor ray --ray-address auto --out /shared/runs/paper
rtff evaluate --suite mact --workers 2 --out runs/mact   # the expert's Full row beside MACT's
rtff evaluate --coarse mact --set coarse.checkpoint=runs/mact/best/pretrained_model
rtff evaluate --trials 5 --record --out runs/eval   # and a rerun recording of every trial
rtff evaluate --fabric my_fabric.yaml --template my_panel.dxf --targets targets.json
rtff evaluate --config my_cell.yaml --set tree.thresholds.flatness.enter=0.96
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff evaluate``."""
    from app.config_files import add_config_arguments
    from app.executors import add_executor_arguments

    add_config_arguments(parser)
    parser.add_argument(
        "--out", type=Path, default=Path("runs/evaluate"), metavar="DIR", help="report folder"
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a report already in --out (its results, trials, plots and recordings)",
    )
    parser.add_argument(
        "--suite",
        choices=["paper", "mact"],
        help="paper: the paper's Table I variants that run in simulation (Full, w/o VS, five "
        "fabrics, 80 %% scale); mact: the expert's Full row beside MACT's Full and w/o VS rows "
        "and, with --ablation-checkpoints, MACT's ablations (ii) and (iii)",
    )
    parser.add_argument(
        "--ablation-checkpoints",
        type=Path,
        nargs=2,
        metavar=("NO_MESH", "SEGMENTED_DEPTH"),
        help="--suite mact: MACT checkpoints of rtff train-mact --ablation no-mesh and "
        "--ablation segmented-depth (their best/pretrained_model folders)",
    )
    parser.add_argument("--no-vs", action="store_true", help="coarse policy only (90 s)")
    add_estimator_arguments(parser)
    parser.add_argument("--coarse", help="coarse.type: the coarse policy (default: expert)")
    parser.add_argument("--fabric", help="cell.fabric: material preset or YAML file")
    parser.add_argument("--scale", type=positive, help="panel.scale: the panel's scale factor")
    parser.add_argument("--template", help="panel.template: outline (DXF or JSON)")
    parser.add_argument(
        "--targets", type=Path, metavar="FILE", help='JSON list of {"x", "y", "yaw_deg"}'
    )
    parser.add_argument("--trials", type=count, default=20, help="trials per variant")
    parser.add_argument("--seed", type=index, default=0, help="protocol seed (targets, wrinkles)")
    add_workers(parser, config_key=None)
    add_executor_arguments(parser)
    add_timeout(
        parser,
        "task.timeout_s: time limit of each trial, in seconds of sim time (--no-vs trials run "
        "the tree's coarse-only duration)",
    )
    record = parser.add_mutually_exclusive_group()
    record.add_argument(
        "--record",
        action="store_true",
        help="write a rerun recording of every trial to OUT/recordings/ (<variant>_trialNN.rrd)",
    )
    record.add_argument(
        "--no-record",
        dest="record",
        action="store_false",
        help="write no recordings (rtff evaluate's default)",
    )
    add_no_progress(parser, "the trials' progress bar")


SHORTCUTS = {
    "coarse": "coarse.type",
    "fabric": "cell.fabric",
    "scale": "panel.scale",
    "template": "panel.template",
    "timeout": "task.timeout_s",
}
"""Flag attribute -> the key of the config tree it sets."""


def shortcut_overrides(args: argparse.Namespace) -> list[tuple[str, object]]:
    """The config overrides the variant flags of ``rtff evaluate`` stand for."""
    from app.config_files import given_flags

    pairs: list[tuple[str, object]] = [("recording.path", None)]
    pairs += estimator_overrides(args.estimator, args.checkpoint)
    pairs += given_flags(args, SHORTCUTS)
    if args.no_vs:
        pairs.append(("tree.visual_servo", False))
    return pairs


def config_of(args: argparse.Namespace) -> RunConfig:
    """The config the variants of ``rtff evaluate``'s flags start from."""
    from app.config_files import config_from_arguments, flag_names

    flags = {
        **flag_names(SHORTCUTS),
        "estimator.type": "--estimator",
        "estimator.checkpoint": "--checkpoint",
    }
    return config_from_arguments(args, shortcut_overrides(args), flags=flags)


def run(args: argparse.Namespace) -> int:
    """Run the evaluation described by ``args`` and write its report; returns the exit code.

    An interrupt (Ctrl-C) cancels the outstanding trials; the finished ones stay in
    ``--out/trials``.
    """
    from app.evaluation.harness import run_variants
    from app.evaluation.report import clear_report, write_report, write_trial
    from app.evaluation.variants import Variant, describe, mact_suite, paper_suite
    from app.executors import executor_config_of
    from app.run_episode import require_ground_truth
    from app.task import check_targets, protocol_trials, read_targets, sample_targets

    base = config_of(args)
    require_ground_truth(base)
    executor = executor_config_of(args.executor, args.workers, args.ray_address)
    check_output_folder("--out", args.out)
    clear_report(args.out, overwrite=args.overwrite)
    if args.ablation_checkpoints and args.suite != "mact":
        raise ValueError("--ablation-checkpoints belongs to --suite mact")
    if args.suite == "paper":
        variants = paper_suite(base)
    elif args.suite == "mact":
        variants = mact_suite(base, *(args.ablation_checkpoints or (None, None)))
    else:
        variants = [Variant(describe(base), base)]
    template = base.panel.load()
    margin = base.task.target_margin_m
    if args.targets is not None:
        targets = read_targets(args.targets)
        check_targets(template, targets, base.view, margin)
    else:
        targets = sample_targets(template, args.trials, args.seed, base.view, margin)
    trials = protocol_trials(targets, min(args.trials, len(targets)))
    out: Path = args.out
    started = time.perf_counter()
    try:
        runs = run_variants(
            variants,
            trials,
            args.seed,
            executor=executor,
            record_dir=out / "recordings" if args.record else None,
            on_result=lambda result: write_trial(out, result),
            show_progress=not args.no_progress,
        )
    except KeyboardInterrupt:
        print(
            f"rtff: interrupted; the outstanding trials were cancelled, the finished ones are in "
            f"{out / 'trials'}",
            file=sys.stderr,
        )
        return 130
    title = "RTFF evaluation" + (f" (suite: {args.suite})" if args.suite else "")
    rows = write_report(out, runs, title)
    wall = time.perf_counter() - started
    print((out / "results.md").read_text())
    print(f"{sum(r['trials'] for r in rows)} trials in {wall:.0f} s wall time; report in {out}/")
    return 0
