"""``rtff train-gat``: the command line of :func:`perception.gat.training.train`."""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import replace


def run_train(args: argparse.Namespace) -> int:
    """Run ``rtff train-gat`` from parsed arguments."""
    from perception.gat import MeshGATConfig
    from perception.gat.losses import LossWeights
    from perception.gat.training import TrainConfig, train

    model = replace(
        MeshGATConfig(),
        encoder_width=args.encoder_width,
        hidden=args.hidden,
        heads=args.heads,
        layers=args.layers,
        iterations=args.iterations,
    )
    config = TrainConfig(
        data=args.data,
        out=args.out,
        epochs=args.epochs,
        batch_size=args.batch_size,
        learning_rate=args.lr,
        lr_schedule=args.lr_schedule,
        weights=LossWeights(args.lambda_key, args.lambda_cham, args.lambda_orientation),
        seed=args.seed,
        threads=args.threads,
        device=args.device,
        max_minutes=args.max_minutes,
        resume=args.resume,
        model=model,
        progress=not args.no_progress,
    )
    command = "rtff " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    state = train(config, command=command)
    print(f"best validation MVE {state['best_mve_m'] * 1e3:.2f} mm at epoch {state['best_epoch']}")
    return 0
