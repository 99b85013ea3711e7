"""``rtff eval-perception``: the command line of :mod:`perception.gat.evaluation`."""

from __future__ import annotations

import argparse


def run_eval(args: argparse.Namespace) -> int:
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
