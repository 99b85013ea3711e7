"""``rtff estimate --frames FILE``: the estimator over recorded frames, offline.

The frames come from the recorded-frames camera (:mod:`hardware.recorded`): an ``.rrd`` that
``rtff run --record`` wrote with ``recording.frames`` (every call of the run's estimator: frame,
arm states, time, target and what it returned) or an episode of a demonstration dataset (its
block-averaged depth, with the arm states and targets of its frames). The config is the one the
recording was made with (``--config`` replaces it; the flags and ``--set`` change it), so the
estimator is the run's: the learned one by default, as for ``rtff run``; a run that used the
oracle is replayed with the learned estimator, since a recording holds no true mesh.

``--out DIR`` receives ``estimates.npz`` and ``summary.json`` (:func:`write_results` documents
both); ``--record`` also writes a rerun recording of the estimates
(:class:`app.recording.ReplayRecorder`). Where the recording holds the run's estimates, the
summary says how far the replayed ones are from them.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field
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
    from perception.estimator import FabricStateEstimator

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
ESTIMATES_FILE = "estimates.npz"
SUMMARY_FILE = "summary.json"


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


def build_estimator(config: RunConfig, source: ReplaySource) -> FabricStateEstimator:
    """The config's estimator, for the recording's panel, pad radius and seed.

    Raises:
        ValueError: it cannot be built here (its checkpoint is missing, made for another
            panel, ...), in one line.
    """
    from app.assembly import estimator_error
    from app.config import SHIPPED_CHECKPOINT
    from perception.estimator import EstimatorContext

    checkpoint = getattr(config.estimator, "checkpoint", None)
    if checkpoint is not None and not Path(checkpoint).is_file():
        # the recorded path is the recording machine's, e.g. of the checkpoint rtff ships
        raise ValueError(
            f"estimator.checkpoint {checkpoint} does not exist on this machine; give the "
            f"checkpoint the run used: --checkpoint PATH (the one this rtff ships: "
            f"{SHIPPED_CHECKPOINT})"
        )
    context = EstimatorContext(config.panel.load(), source.pad_radius_m, seed=source.seed)
    try:
        return config.estimator.build(context)
    except ValueError as error:
        raise ValueError(estimator_error(error, config)) from None


@dataclass
class Replay:
    """The estimates of a replay, call by call.

    Attributes:
        times_s: each call's time, s.
        frame_timestamps_s: each call's frame's capture time, s.
        seconds: each call's duration, s.
        vertices: each call's estimate ``V̂`` (N, 3), None where it yielded none.
        run_vertices: the recorded run's estimate of each call, None where it yielded none;
            empty when the recording holds no estimates.
    """

    times_s: list[float] = field(default_factory=list)
    frame_timestamps_s: list[float] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    vertices: list[np.ndarray | None] = field(default_factory=list)
    run_vertices: list[np.ndarray | None] = field(default_factory=list)

    def comparison(self) -> dict | None:
        """How far the replayed estimates are from the run's, None without the run's.

        ``max_difference_m`` and ``mean_difference_m`` are over the vertex distances
        ``‖V̂_replay − V̂_run‖`` of every call where both yielded an estimate;
        ``yield_mismatches`` counts the calls where only one of them did.
        """
        if not self.run_vertices:
            return None
        pairs = [
            (mine, theirs)
            for mine, theirs in zip(self.vertices, self.run_vertices, strict=True)
            if mine is not None and theirs is not None
        ]
        mismatches = sum(
            (mine is None) != (theirs is None)
            for mine, theirs in zip(self.vertices, self.run_vertices, strict=True)
        )
        distances = np.concatenate(
            [np.linalg.norm(mine - theirs, axis=1) for mine, theirs in pairs] or [np.zeros(0)]
        )
        return {
            "compared_calls": len(pairs),
            "yield_mismatches": int(mismatches),
            "max_difference_m": float(distances.max()) if len(distances) else None,
            "mean_difference_m": float(distances.mean()) if len(distances) else None,
        }


def replay(
    source: ReplaySource,
    estimator: FabricStateEstimator,
    recorder=None,
    progress: bool = True,
) -> Replay:
    """Run ``estimator`` over the source's calls in order, through the recorded-frames camera.

    Args:
        source: the recording.
        estimator: the estimator (reset first).
        recorder: an :class:`app.recording.ReplayRecorder` to log every call to, or None.
        progress: show a progress bar.
    """
    from tqdm import tqdm

    from hardware.recorded import RecordedCamera

    result = Replay()
    estimator.reset()
    with RecordedCamera(source) as camera:
        for _ in tqdm(range(len(source)), desc="estimate", unit="frame", disable=not progress):
            frame = camera.read()
            call = camera.last_call
            started = time.perf_counter()
            estimate = estimator.estimate(frame, call.arms, call.time_s, call.target)
            result.seconds.append(time.perf_counter() - started)
            result.times_s.append(call.time_s)
            result.frame_timestamps_s.append(float(frame.timestamp))
            result.vertices.append(None if estimate is None else estimate.vertices)
            run_vertices = None if call.run_estimate is None else call.run_estimate.vertices
            if source.holds_estimates:
                result.run_vertices.append(run_vertices)
            if recorder is not None:
                recorder.log_call(call.time_s, frame, call.target, estimate, run_vertices)
    return result


def _stack(vertices: list[np.ndarray | None], count: int) -> np.ndarray:
    """(K, N, 3) float64, NaN for the calls that yielded nothing."""
    stacked = np.full((len(vertices), count, 3), np.nan)
    for k, mesh in enumerate(vertices):
        if mesh is not None:
            stacked[k] = mesh
    return stacked


def write_results(out: Path, result: Replay, faces: np.ndarray, summary: dict) -> tuple[Path, Path]:
    """Write ``estimates.npz`` and ``summary.json`` into ``out``.

    ``estimates.npz`` holds, for K calls and a template of N vertices and F triangles:
    ``times_s`` (K,) the calls' times, s; ``frame_timestamps_s`` (K,) the frames' capture times,
    s; ``seconds`` (K,) each call's duration, s; ``yielded`` (K,) bool; ``vertices`` (K, N, 3)
    the estimates in Σw, m (NaN where none was yielded); ``faces`` (F, 3); and, where the
    recording holds the run's estimates, ``run_yielded`` and ``run_vertices`` alike.
    ``summary.json`` is ``summary``.

    Returns:
        The two paths.
    """
    count = len(faces) and int(np.max(faces)) + 1
    arrays = {
        "times_s": np.asarray(result.times_s, dtype=float),
        "frame_timestamps_s": np.asarray(result.frame_timestamps_s, dtype=float),
        "seconds": np.asarray(result.seconds, dtype=float),
        "yielded": np.array([v is not None for v in result.vertices], dtype=bool),
        "vertices": _stack(result.vertices, count),
        "faces": np.asarray(faces, dtype=np.int64),
    }
    if result.run_vertices:
        arrays["run_yielded"] = np.array([v is not None for v in result.run_vertices], bool)
        arrays["run_vertices"] = _stack(result.run_vertices, count)
    out.mkdir(parents=True, exist_ok=True)
    estimates, summary_path = out / ESTIMATES_FILE, out / SUMMARY_FILE
    np.savez_compressed(estimates, **arrays)
    summary_path.write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n")
    return estimates, summary_path


def run(args: argparse.Namespace) -> int:
    """Run ``rtff estimate`` from parsed arguments; the exit status."""
    from app.commands.run import describe_estimator
    from app.config_files import encode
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
