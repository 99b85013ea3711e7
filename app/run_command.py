"""``rtff run``: one RTFF episode in simulation with a progress line, a summary and a recording.

Examples::

    rtff run                                    # seed 0, random target, recording in runs/
    rtff run --seed 3 --target 0.05 -0.02 30    # target x, y (m) and yaw (degrees)
    rtff run --no-vs --fabric cotton_light --scale 0.8 --json runs/no_vs.json --no-record
    rtff run --show-tree --timeout 20           # print the live tree on every status change
    rtff run --estimator oracle                 # the simulator's true mesh instead of the camera

The estimator is ``auto`` by default: the learned one (segmentation, MeshGAT, refinement) with
the shipped checkpoint ``models/gat_default.safetensors`` when that file is present, else the
oracle.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TextIO

from app.run_episode import (
    COARSE_POLICIES,
    ESTIMATORS,
    SHIPPED_CHECKPOINT,
    EpisodeProgress,
    EpisodeSpec,
    NotAvailableError,
    run_episode,
)

RUNS_DIR = Path("runs")
_LOG_PERIOD_S = 5.0  # progress line period when the output is not a terminal


def default_recording_path(seed: int) -> Path:
    """Where ``rtff run`` writes the recording unless told otherwise."""
    return RUNS_DIR / f"episode_seed{seed}.rrd"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff run``."""
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    parser.add_argument(
        "--target",
        type=float,
        nargs=3,
        metavar=("X", "Y", "YAW"),
        help="target pose: x, y in metres and yaw in degrees (default: random in the camera view)",
    )
    parser.add_argument(
        "--template", type=Path, help="panel outline, .dxf or .json (default: T-shirt panel)"
    )
    parser.add_argument(
        "--fabric", default="default", help="material preset or YAML file (default: default)"
    )
    parser.add_argument("--scale", type=float, default=1.0, help="panel scale (default: 1.0)")
    parser.add_argument(
        "--orientation",
        type=float,
        default=0.0,
        metavar="DEG",
        help="neckline orientation of the wrinkled start, degrees (default: 0)",
    )
    parser.add_argument(
        "--no-vs", action="store_true", help="ablation w/o VS: coarse policy only for 90 s"
    )
    parser.add_argument(
        "--estimator",
        choices=("auto", *ESTIMATORS),
        default="auto",
        help="fabric-state estimator (default: auto, the learned one when the shipped "
        "checkpoint is present, else the oracle)",
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        metavar="PATH",
        help="MeshGAT checkpoint (.safetensors) of the learned estimator (default: "
        "models/gat_default.safetensors)",
    )
    parser.add_argument("--coarse", choices=COARSE_POLICIES, default="expert")
    parser.add_argument(
        "--timeout", type=float, default=180.0, help="episode limit, sim seconds (default: 180)"
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON")
    record = parser.add_mutually_exclusive_group()
    record.add_argument(
        "--record",
        type=Path,
        metavar="PATH",
        help="rerun recording (.rrd) to write (default: runs/episode_seed<SEED>.rrd)",
    )
    record.add_argument("--no-record", action="store_true", help="write no recording")
    parser.add_argument(
        "--show-tree", action="store_true", help="print the live tree on every status change"
    )


def resolve_estimator(
    estimator: str, checkpoint: Path | None, shipped: Path = SHIPPED_CHECKPOINT
) -> tuple[str, Path | None]:
    """The estimator and checkpoint that ``--estimator`` and ``--checkpoint`` ask for.

    ``auto`` is the learned estimator when a checkpoint is given or the shipped one exists, else
    the oracle; ``learned`` without a checkpoint takes the shipped one when it exists (else the
    spec refuses it with a message).
    """
    if estimator == "oracle":
        return "oracle", checkpoint
    if checkpoint is None and shipped.is_file():
        checkpoint = shipped
    if estimator == "auto":
        return ("learned", checkpoint) if checkpoint is not None else ("oracle", None)
    return estimator, checkpoint


def spec_from_arguments(args: argparse.Namespace) -> EpisodeSpec:
    """The episode the parsed flags describe."""
    record = None if args.no_record else (args.record or default_recording_path(args.seed))
    estimator, checkpoint = resolve_estimator(args.estimator, args.checkpoint)
    return EpisodeSpec(
        seed=args.seed,
        target=tuple(args.target) if args.target else None,
        template=args.template,
        fabric=args.fabric,
        scale=args.scale,
        orientation_deg=args.orientation,
        estimator=estimator,
        coarse=args.coarse,
        visual_servo=not args.no_vs,
        timeout_s=args.timeout,
        record=record,
        show_tree=args.show_tree,
        checkpoint=checkpoint,
    )


class ProgressLine:
    """Shows phase, ‖ē‖, Φ and sim time: one rewritten line on a terminal, else a line each 5 s.

    Args:
        stream: where to write.
    """

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.live = stream.isatty()
        self._next_log = 0.0
        self._phase = None

    def __call__(self, progress: EpisodeProgress) -> None:
        """Show one tick."""
        point = progress.point
        if progress.tree_snapshot is not None:
            self._end_line()
            print(progress.tree_snapshot, file=self.stream)
        error_mm = point.mean_error_m * 1e3
        text = (
            f"t={point.time_s:6.2f} s  {point.phase or '-':<8} ‖ē‖={error_mm:6.1f} mm"
            f"  Φ={point.flatness:.3f}  {progress.active}"
        )
        if self.live:
            self.stream.write("\r" + text[:110].ljust(110))
            self.stream.flush()
        elif point.time_s >= self._next_log - 1e-9 or point.phase != self._phase:
            print(text, file=self.stream)
            self._next_log = point.time_s + _LOG_PERIOD_S
        self._phase = point.phase

    def close(self) -> None:
        """End the live line."""
        self._end_line()

    def _end_line(self) -> None:
        if self.live:
            self.stream.write("\n")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    """Run the episode the flags describe, print its summary; the exit status."""
    spec = spec_from_arguments(args)  # a ValueError names the bad flag's constraint
    print(
        "estimator       "
        + (f"learned ({spec.checkpoint})" if spec.estimator == "learned" else "oracle (true mesh)")
    )
    line = ProgressLine(sys.stdout)
    try:
        result = run_episode(spec, line)
    except NotAvailableError as error:
        print(f"rtff: error: {error}", file=sys.stderr)
        return 2
    finally:
        line.close()
    print(result.format_summary())
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result.to_json(), indent=2, ensure_ascii=False) + "\n")
        print(f"summary JSON    {args.json}")
    if spec.record is not None:
        print(f"recording       {spec.record}")
        print(f"open it with    .venv/bin/rerun {spec.record}")
    return 0
