"""``rtff evaluate``: the method's protocol for one or more variants, with a report.

Examples::

    rtff evaluate --out runs/eval                       # the full method, 20 trials
    rtff evaluate --no-vs --trials 5 --out runs/no_vs   # the ablation without visual servoing
    rtff evaluate --suite paper --workers 2 --out runs/paper
    rtff evaluate --fabric my_fabric.yaml --template my_panel.dxf --targets targets.json
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from app.evaluation.variants import COARSE_POLICIES, ESTIMATORS, Variant, describe, paper_suite


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff evaluate``."""
    parser.add_argument("--out", type=Path, default=Path("runs/evaluate"), help="report folder")
    parser.add_argument("--suite", choices=["paper"], help="run the rows of Table I that exist")
    parser.add_argument("--no-vs", action="store_true", help="coarse policy only (90 s)")
    parser.add_argument("--estimator", choices=ESTIMATORS, default="oracle")
    parser.add_argument("--coarse", choices=COARSE_POLICIES, default="expert")
    parser.add_argument(
        "--checkpoint",
        type=Path,
        help="MeshGAT checkpoint of --estimator learned (.safetensors; default: the shipped "
        "models/gat_default.safetensors)",
    )
    parser.add_argument("--fabric", default="default", help="material preset or YAML file")
    parser.add_argument("--scale", type=float, default=1.0, help="panel scale factor")
    parser.add_argument("--template", help="panel outline (DXF or JSON); default: T-shirt panel")
    parser.add_argument("--targets", type=Path, help='JSON list of {"x", "y", "yaw_deg"}')
    parser.add_argument("--trials", type=int, default=20, help="trials per variant (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="protocol seed (targets, wrinkles)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes")
    parser.add_argument("--timeout", type=float, default=180.0, help="episode limit, sim s")
    parser.add_argument("--record", action="store_true", help="write a rerun recording per trial")


def _template(args: argparse.Namespace):
    from perception.template import TemplateMesh, default_template

    template = default_template() if args.template is None else TemplateMesh.load(args.template)
    return template if args.scale == 1.0 else template.scaled(args.scale)


def run(args: argparse.Namespace) -> int:
    """Run the evaluation described by ``args`` and write its report; returns the exit code."""
    from app.evaluation.harness import run_variants
    from app.evaluation.protocol import protocol_trials, read_targets, sample_targets
    from app.evaluation.report import write_report, write_trial
    from app.run_command import resolve_estimator

    if args.trials < 1:
        raise ValueError(f"--trials must be >= 1, got {args.trials}")
    estimator, checkpoint = resolve_estimator(args.estimator, args.checkpoint)
    base = Variant(
        visual_servo=not args.no_vs,
        estimator=estimator,
        coarse=args.coarse,
        fabric=args.fabric,
        scale=args.scale,
        template=args.template,
        checkpoint=None if checkpoint is None else str(checkpoint),
    )
    variants = paper_suite(base) if args.suite == "paper" else [replace(base, name=describe(base))]
    if args.targets is not None:
        targets = read_targets(args.targets)
    else:
        targets = sample_targets(_template(args), args.trials, args.seed)
    trials = protocol_trials(targets, min(args.trials, len(targets)))
    out: Path = args.out
    started = time.perf_counter()
    runs = run_variants(
        variants,
        trials,
        args.seed,
        workers=args.workers,
        timeout_s=args.timeout,
        record_dir=out / "recordings" if args.record else None,
        on_result=lambda result: write_trial(out, result),
    )
    title = "RTFF evaluation" + (" (suite: paper)" if args.suite else "")
    rows = write_report(out, runs, title)
    wall = time.perf_counter() - started
    print((out / "results.md").read_text())
    print(f"{sum(r['trials'] for r in rows)} trials in {wall:.0f} s wall time; report in {out}/")
    return 0
