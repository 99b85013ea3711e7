"""Replaying recorded frames through a fabric-state estimator (``rtff estimate --frames``).

:func:`replay` runs an estimator over a :class:`~hardware.recorded.ReplaySource`'s calls in
order, through the recorded-frames camera, and collects a :class:`Replay`;
:func:`write_results` writes its ``estimates.npz`` and ``summary.json``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from app.config import RunConfig
    from hardware.recorded import ReplaySource
    from perception.estimator import FabricStateEstimator

ESTIMATES_FILE = "estimates.npz"
SUMMARY_FILE = "summary.json"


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
