"""``rtff estimate --frames FILE``: the estimator over recorded frames, offline.

The frames come from the recorded-frames camera (:mod:`hardware.recorded`): an ``.rrd`` that
``rtff run --record`` wrote with ``recording.frames`` (every call of the run's estimator: frame,
arm states, time, target and what it returned) or an episode of a demonstration dataset (its
block-averaged depth, with the arm states and targets of its frames). The config is the one the
recording was made with (``--config`` replaces it; the flags and ``--set`` change it), so the
estimator is the run's: the learned one by default, as for ``rtff run``; a run that used the
oracle is replayed with the learned estimator, since a recording holds no true mesh.

``--out DIR`` receives ``estimates.npz`` and ``summary.json``
(:func:`app.frame_replay.write_results` documents both); ``--record`` also writes a rerun
recording of the estimates (:class:`app.recording.ReplayRecorder`). Where the recording holds
the run's estimates, the summary says how far the replayed ones are from them.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.commands._arguments import (
    add_no_progress,
    check_output_file,
    check_output_folder,
    index,
)

if TYPE_CHECKING:
    from app.config import RunConfig
    from hardware.recorded import ReplaySource

NAME = "estimate"
ORDER = 102
HELP = "run the estimator over recorded frames (an rtff recording or a demonstration dataset)"
DESCRIPTION = (
    "Replays the frames of a recording made with `rtff run --record --record-frames`"
    " (or a demonstration dataset's depth) through the fabric-state estimator, in order; writes "
    "the estimates and a summary, and compares them with the run's own estimates."
)
EXAMPLES = """\
rtff run --seed 3 --record runs/ep3.rrd --record-frames  # record the estimator's input
rtff estimate --frames runs/ep3.rrd --out runs/ep3_replay           # estimates.npz, summary.json
rtff estimate --frames runs/ep3.rrd --out runs/ep3_replay --record runs/ep3_replay/estimates.rrd
rtff estimate --frames runs/ep3.rrd --out runs/other --checkpoint runs/gat/best.safetensors
rtff estimate --frames data/demos --episode 4 --out runs/demo4      # a dataset's depth frames
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff estimate``."""
    from app.config_files import add_config_arguments

    add_config_arguments(
        parser, config_help="YAML config file (default: the config the recording was made with)"
    )
    parser.add_argument(
        "--frames",
        type=Path,
        required=True,
        metavar="PATH",
        help="an .rrd recorded with recording.frames, or a demonstration dataset folder",
    )
    parser.add_argument(
        "--episode", type=index, default=0, metavar="N", help="the dataset's episode to replay"
    )
    parser.add_argument(
        "--template",
        type=Path,
        metavar="PATH",
        help="panel.template: the panel's outline (default: the recording's config's)",
    )
    parser.add_argument(
        "--estimator",
        choices=("auto", "learned"),
        default="auto",
        help="estimator.type: auto keeps the recording's estimator, or takes the learned one "
        "when the run used the oracle (it reads the simulator's true mesh, which a recording "
        "does not hold)",
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        metavar="PATH",
        help="estimator.checkpoint: MeshGAT .safetensors (default: the recording's config's)",
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="folder for the estimates"
    )
    parser.add_argument(
        "--record", type=Path, metavar="PATH", help="also write a rerun recording (.rrd)"
    )
    add_no_progress(parser, "the progress bar")


def estimator_overrides(args: argparse.Namespace, base: RunConfig) -> list[tuple[str, object]]:
    """The overrides of ``--estimator``, ``--checkpoint`` and ``--template`` on ``base``."""
    from perception.estimator import OracleConfig

    pairs: list[tuple[str, object]] = []
    if args.template is not None:
        pairs.append(("panel.template", str(args.template)))
    if args.estimator == "learned" or isinstance(base.estimator, OracleConfig):
        pairs.append(("estimator.type", "learned"))
    if args.checkpoint is not None:
        pairs.append(("estimator.checkpoint", str(args.checkpoint)))
    return pairs


def config_of(args: argparse.Namespace, source: ReplaySource) -> RunConfig:
    """The config to replay with: the recording's (or ``--config``'s), then the flags, ``--set``.

    Raises:
        ValueError: the recording holds no config this rtff can read (and no ``--config`` is
            given), or a flag or ``--set`` is invalid.
    """
    import yaml

    from app.config_files import ConfigError, config_from_arguments, load_config

    base = None
    if args.config is None:
        recorded = yaml.safe_load(source.config_text) if source.config_text else None
        if not isinstance(recorded, dict):
            raise ValueError(
                f"{source.path} holds no run config; give the config it was made with: --config"
            )
        try:
            base = load_config(overrides=list(recorded.items()), packaged=None)
        except ConfigError as error:
            raise ValueError(
                f"{source.path}: its config does not fit this rtff ({error}); give one with "
                "--config"
            ) from None
    flags = {
        "estimator.type": "--estimator",
        "estimator.checkpoint": "--checkpoint",
        "panel.template": "--template",
    }
    shortcuts = estimator_overrides(args, base or load_config(args.config))
    return config_from_arguments(args, shortcuts, base=base, packaged=None, flags=flags)


def run(args: argparse.Namespace) -> int:
    """Run ``rtff estimate`` from parsed arguments; the exit status."""
    from app.commands.run import describe_estimator
    from app.config_files import encode
    from app.frame_replay import build_estimator, replay, write_results
    from app.recording import ReplayRecorder
    from hardware.recorded import open_recording
    from perception.provenance import made_by

    check_output_folder("--out", args.out)
    if args.record is not None:
        check_output_file("--record", args.record)
    source = open_recording(args.frames, args.episode)
    config = config_of(args, source)
    estimator = build_estimator(config, source)
    faces = config.panel.load().faces
    print(f"frames          {len(source)} ({source.description} {source.path})")
    print(f"estimator       {describe_estimator(config)}")
    recorder = None if args.record is None else ReplayRecorder(args.record, faces, encode(config))
    try:
        result = replay(source, estimator, recorder, progress=not args.no_progress)
    finally:
        if recorder is not None:
            recorder.close()
    seconds = np.asarray(result.seconds)
    comparison = result.comparison()
    summary = {
        "frames": len(result.times_s),
        "source": {"path": str(source.path), "kind": source.description},
        "estimator": describe_estimator(config),
        "yielded": sum(v is not None for v in result.vertices),
        "mean_seconds_per_frame": float(seconds.mean()) if len(seconds) else None,
        "comparison_with_run": comparison,
        "config": encode(config),
        "made_by": made_by(),
    }
    estimates, summary_path = write_results(args.out, result, faces, summary)
    print(f"estimates       {summary['yielded']} of {summary['frames']} frames yielded one")
    if len(seconds):
        print(f"time per frame  {seconds.mean() * 1e3:.1f} ms mean, {seconds.max() * 1e3:.1f} max")
    if comparison is None:
        print("vs the run's    nothing to compare: the source holds no estimates of its frames")
    elif comparison["compared_calls"]:
        print(
            f"vs the run's    max {comparison['max_difference_m'] * 1e3:.4f} mm, mean "
            f"{comparison['mean_difference_m'] * 1e3:.4f} mm over {comparison['compared_calls']}"
            f" calls; {comparison['yield_mismatches']} calls where only one yielded"
        )
    else:
        print(f"vs the run's    {comparison['yield_mismatches']} calls where only one yielded")
    print(f"written         {estimates}, {summary_path}")
    if args.record is not None:
        print(f"recording       {args.record}")
    return 0
