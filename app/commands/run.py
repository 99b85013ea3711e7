"""``rtff run``: one RTFF run with a progress line, a summary and a recording.

In simulation the summary is measured on the true mesh; on a real cell (no ground truth) on the
tree's own estimate, and it says so.

The flags are shortcuts for keys of the config tree (see :func:`shortcut_overrides`); the
estimator is ``auto`` by default, as for ``rtff evaluate`` (see
:func:`app.commands._arguments.estimator_overrides`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from app.commands._arguments import (
    add_estimator_arguments,
    add_no_progress,
    add_timeout,
    check_output_file,
    estimator_overrides,
    finite,
    index,
    positive,
)

if TYPE_CHECKING:
    from app.config import RunConfig
    from app.run_episode import EpisodeProgress, EpisodeResult, EstimatedEpisodeResult
    from app.runtime import OverrunReport

NAME = "run"
ORDER = 40
HELP = "run one RTFF episode, in simulation or on a real cell"
DESCRIPTION = (
    "Random wrinkled start, random (or given) target, estimator, coarse policy and the behaviour "
    "tree at 20 Hz of sim time until Done, a safety stop or the timeout; prints a progress line "
    "and a summary, writes a rerun recording. On a real cell (no ground truth) the summary is the "
    "tree's own estimate, labelled so."
)
EXAMPLES = """\
rtff run                                    # seed 0, a random target, the packaged config
rtff run --seed 3 --target 0.05 -0.02 30    # target x, y (m) and yaw (degrees)
rtff run --targets line.json                # several targets, reached one after the other
rtff run --no-vs --fabric cotton_light --scale 0.8 --json runs/no_vs.json --no-record
rtff run --show-tree --timeout 20           # print the live tree on every status change
rtff run --estimator oracle                 # the simulator's true mesh instead of the camera
rtff run --spawn                            # also watch it live in a rerun viewer
rtff run --record-frames                    # also what the estimator saw: rtff estimate --frames
rtff run --cell can-emulated                # the simulator behind the CAN bus, in real time
rtff run --config my_cell.yaml --timeout 60 # a real cell: metrics on the tree's estimate
rtff run --set tree.thresholds.flatness.enter=0.96
"""
_LOG_PERIOD_S = 5.0  # progress line period when the output is not a terminal


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff run`` (also those of ``rtff config show``)."""
    from app.config import DEFAULT_VIEWER_URL, SPAWN_VIEWER
    from app.config_files import add_config_arguments

    add_config_arguments(parser)
    parser.add_argument("--seed", type=index, help="task.seed: episode seed (default: 0)")
    targets = parser.add_mutually_exclusive_group()
    targets.add_argument(
        "--target",
        type=finite,
        nargs=3,
        metavar=("X", "Y", "YAW"),
        help="task.targets: one target, x, y in metres and yaw in degrees (default: random in "
        "the camera's view)",
    )
    targets.add_argument(
        "--targets",
        type=Path,
        metavar="FILE",
        help='task.targets: a JSON list of {"x", "y", "yaw_deg"}, reached one after the other',
    )
    parser.add_argument(
        "--template", type=Path, help="panel.template: outline, .dxf or .json (default: T-shirt)"
    )
    parser.add_argument("--piece", help="panel.piece: the piece of an AAMA / ASTM pattern file")
    parser.add_argument("--size", help="panel.size: the piece's size")
    parser.add_argument(
        "--cell",
        help="cell.type: sim (default), can-emulated (the simulator behind the CAN bus, on the "
        "wall clock) or another registered cell",
    )
    parser.add_argument(
        "--can.interface",
        dest="can_interface",
        metavar="NAME",
        help="cell.can.interface: python-can interface (virtual, socketcan, pcan, kvaser, ...)",
    )
    parser.add_argument(
        "--can.channel", dest="can_channel", metavar="NAME", help="cell.can.channel"
    )
    parser.add_argument(
        "--can.bitrate", dest="can_bitrate", type=index, metavar="BPS", help="cell.can.bitrate"
    )
    parser.add_argument("--fabric", help="cell.fabric: material preset or YAML file")
    parser.add_argument("--scale", type=positive, help="panel.scale (default: 1.0)")
    parser.add_argument(
        "--orientation",
        type=finite,
        metavar="DEG",
        help="task.orientation_deg: neckline orientation of the wrinkled start (default: 0)",
    )
    parser.add_argument(
        "--no-vs", action="store_true", help="tree.visual_servo=false: coarse policy only, 90 s"
    )
    add_estimator_arguments(parser)
    parser.add_argument("--coarse", help="coarse.type: the coarse policy (default: expert)")
    add_timeout(parser, "task.timeout_s: time limit per target, in seconds of the cell's clock")
    parser.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON")
    record = parser.add_mutually_exclusive_group()
    record.add_argument(
        "--record",
        type=Path,
        nargs="?",
        const=True,
        metavar="PATH",
        help="recording.path: the rerun recording (.rrd) to write; without PATH the config's, "
        "runs/episode_seed<SEED>.rrd (rtff run records unless --no-record)",
    )
    record.add_argument("--no-record", action="store_true", help="recording.path=null: no file")
    parser.add_argument(
        "--record-frames",
        action="store_true",
        help="recording.frames=true: also record every estimator call losslessly (full-resolution "
        "RGB-D, arm states, target), for rtff estimate --frames (about 14 MB per second)",
    )
    viewer = parser.add_mutually_exclusive_group()
    viewer.add_argument(
        "--spawn",
        dest="viewer",
        action="store_const",
        const=SPAWN_VIEWER,
        help=f"recording.viewer={SPAWN_VIEWER}: also start a rerun viewer and stream the run to "
        "it live, beside the file",
    )
    viewer.add_argument(
        "--connect",
        dest="viewer",
        nargs="?",
        const=DEFAULT_VIEWER_URL,
        metavar="URL",
        help="recording.viewer=URL: also stream the run live to the rerun viewer at URL "
        f"(without URL: {DEFAULT_VIEWER_URL}, a viewer started with `rerun` on this machine)",
    )
    parser.add_argument(
        "--show-tree", action="store_true", help="print the live tree on every status change"
    )
    add_no_progress(parser, "the progress line (the summary is still printed)")


SHORTCUTS = (
    ("seed", "task.seed"),
    ("cell", "cell.type"),
    ("can_interface", "cell.can.interface"),
    ("can_channel", "cell.can.channel"),
    ("can_bitrate", "cell.can.bitrate"),
    ("template", "panel.template"),
    ("piece", "panel.piece"),
    ("size", "panel.size"),
    ("fabric", "cell.fabric"),
    ("scale", "panel.scale"),
    ("orientation", "task.orientation_deg"),
    ("coarse", "coarse.type"),
    ("timeout", "task.timeout_s"),
    ("viewer", "recording.viewer"),
)
"""Flag attribute -> the key of the config tree it sets (the flags that set one key)."""
FLAGS = {
    **{key: "--" + flag.replace("can_", "can.") for flag, key in SHORTCUTS},
    "task.targets": "--target/--targets",
    "tree.visual_servo": "--no-vs",
    "estimator.type": "--estimator",
    "estimator.checkpoint": "--checkpoint",
    "recording.path": "--record",
    "recording.viewer": "--spawn/--connect",
    "recording.frames": "--record-frames",
}
"""Key of the config tree -> the flag that sets it, for error messages."""


def shortcut_overrides(args: argparse.Namespace) -> list[tuple[str, object]]:
    """The config overrides the shortcut flags of ``rtff run`` stand for."""
    from app.task import read_targets

    pairs: list[tuple[str, object]] = []
    for flag, key in SHORTCUTS:
        value = getattr(args, flag, None)
        if value is not None:
            pairs.append((key, str(value) if isinstance(value, Path) else value))
    if args.target is not None:
        x, y, yaw = args.target
        pairs.append(("task.targets", [{"x": x, "y": y, "yaw_deg": yaw}]))
    if args.targets is not None:
        targets = read_targets(args.targets)
        pairs.append(("task.targets", [vars(t) for t in targets]))
    if args.no_vs:
        pairs.append(("tree.visual_servo", False))
    if isinstance(args.record, Path):
        pairs.append(("recording.path", str(args.record)))
    if args.no_record:
        pairs.append(("recording.path", None))
    if args.record_frames:
        pairs.append(("recording.frames", True))
    return pairs + estimator_overrides(args.estimator, args.checkpoint)


def config_of(args: argparse.Namespace) -> RunConfig:
    """The resolved config of ``rtff run``'s flags.

    Raises:
        ValueError: ``--record`` without a path, and the config names no recording file.
    """
    from app.config_files import config_from_arguments

    config = config_from_arguments(args, shortcut_overrides(args), flags=FLAGS)
    if args.record is True and config.recording.path is None:
        raise ValueError("--record: the config names no recording file; give one: --record PATH")
    return config


class ProgressLine:
    """Shows phase, ‖ē‖, Φ and time: one rewritten line on a terminal, else a line each 5 s.

    On a cell without ground truth ‖ē‖ and Φ are the tree's estimate's, and labelled so.

    Args:
        stream: where to write.
        show_line: show the progress line (False: only the tree snapshots, if any, are printed).
    """

    def __init__(self, stream: TextIO, show_line: bool = True) -> None:
        self.stream = stream
        self.show_line = show_line
        self.live = show_line and stream.isatty()
        self._next_log = 0.0
        self._phase = None

    def __call__(self, progress: EpisodeProgress) -> None:
        """Show one tick."""
        point = progress.point
        if progress.tree_snapshot is not None:
            self._end_line()
            print(progress.tree_snapshot, file=self.stream)
        if not self.show_line:
            return
        if progress.measured_on == "truth":
            error_mm = point.mean_error_m * 1e3
            text = (
                f"t={point.time_s:6.2f} s  {point.phase or '-':<8} ‖ē‖={error_mm:6.1f} mm"
                f"  Φ={point.flatness:.3f}  {progress.active}"
            )
        else:  # a cell without ground truth: the tree's estimate, none before the first
            error = "     -" if point.mean_error_m is None else f"{point.mean_error_m * 1e3:6.1f}"
            flat = "    -" if point.flatness is None else f"{point.flatness:.3f}"
            text = (
                f"t={point.time_s:6.2f} s  {point.phase or '-':<8} estimated ‖ē‖={error} mm"
                f"  Φ={flat}  {progress.active}"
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


def describe_estimator(config: RunConfig) -> str:
    """One line naming the estimator a config uses."""
    kind = config.estimator.get_choice_name(type(config.estimator))
    checkpoint = getattr(config.estimator, "checkpoint", None)
    if kind == "oracle":
        return "oracle (true mesh)"
    return kind + (f" ({checkpoint})" if checkpoint is not None else "")


def results_json(
    config: RunConfig,
    results: list[EpisodeResult] | list[EstimatedEpisodeResult],
    timing: OverrunReport | None = None,
    cell: dict | None = None,
) -> dict:
    """The JSON of a run: summary and trace (several targets: under ``targets``), config, maker.

    On a cell without ground truth each summary is an estimated one, ``measured_on: estimate``
    (:class:`app.run_episode.EstimatedEpisodeResult`).

    A real-time run adds ``timing`` (the control loop's periods and overruns) and ``cell`` (what
    the cell measured of itself: a CAN cell's latency, bus load and faults). ``made_by`` is
    :func:`perception.provenance.made_by`: version, commit, command, machine.
    """
    from dataclasses import asdict

    from app.config_files import encode
    from perception.provenance import made_by

    extra = {"config": encode(config), "made_by": made_by()}
    if timing is not None:
        extra["timing"] = asdict(timing)
    if cell:
        extra["cell"] = cell
    if len(results) == 1:
        return {**results[0].to_json(), **extra}
    return {"targets": [r.to_json() for r in results], **extra}


def format_cell_report(report: dict) -> list[str]:
    """The summary lines of a CAN cell's report (none for a cell that reports nothing)."""
    link = report.get("link")
    if not link:
        return []
    trip = link["round_trip_ms"]
    jitter = link["sender_jitter_ms"]
    lines = [
        f"CAN link        {link['interface']} at {link['bitrate'] / 1e6:g} Mbit/s, "
        f"bus load {link['bus_load'] * 100:.1f} %, {link['frames_sent']} frames sent, "
        f"{link['frames_received']} received, {link['frames_lost']} lost, "
        f"{link['bad_frames']} bad",
        "round trip      "
        + (f"p50 {trip[0]:.2f} ms, p99 {trip[1]:.2f} ms" if trip else "not measured")
        + f" ({link['round_trips']} samples)",
        f"500 Hz sender   {link['sender_periods']} periods, {link['sender_overruns']} overran"
        + (f", jitter p50 {jitter[0]:.3f} / p99 {jitter[1]:.3f} ms" if jitter else ""),
    ]
    if link["fault"]:
        lines.append(f"link fault      {link['fault']} at t={link['fault_at_s']:.3f} s")
    emulator = report.get("emulator")
    if emulator:
        lines.append(
            f"emulator        {emulator['ticks']} ticks, {emulator['overruns']} late"
            + (f", fault {emulator['fault']}" if emulator["fault"] else "")
        )
    return lines


def run(args: argparse.Namespace) -> int:
    """Run the task the flags describe, print its summary; the exit status."""
    from app.evaluation.variants import describe
    from app.run_episode import run_task
    from perception.segmentation import Sam2UnavailableError

    config = config_of(args)  # a ConfigError names the bad key and value
    if args.json is not None:
        check_output_file("--json", args.json)
    if config.recording.path is not None:
        check_output_file("--record", config.recording.path)
    print(f"variant         {describe(config)}")
    print(f"estimator       {describe_estimator(config)}")
    line = ProgressLine(sys.stdout, show_line=not args.no_progress)
    try:
        task = run_task(config, line, show_tree=args.show_tree)
    except Sam2UnavailableError as error:  # an ImportError: the optional package, not a bug
        raise ValueError(str(error)) from None
    finally:
        line.close()
    results = task.episodes
    for k, result in enumerate(results):
        if len(config.task.targets) > 1:
            print(f"--- target {k + 1} of {len(config.task.targets)}")
        print(result.format_summary())
    if len(results) < len(config.task.targets):
        print(f"stopped after {len(results)} of {len(config.task.targets)} targets")
    if task.timing is not None:
        t = task.timing
        print(
            f"control loop    {t.periods} periods, {t.overruns} overran "
            f"(worst by {t.worst_overrun_s * 1e3:.1f} ms), p99 tick {t.p99_tick_s * 1e3:.1f} ms"
        )
    for line in format_cell_report(task.cell):
        print(line)
    if args.json is not None:
        summary = results_json(config, results, task.timing, task.cell)
        args.json.write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n")
        print(f"summary JSON    {args.json}")
    if config.recording.path is not None:
        print(f"recording       {config.recording.path}")
        print(f"open it with    .venv/bin/rerun {config.recording.path}")
    return 0
