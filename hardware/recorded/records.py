"""What a replay source yields: the estimator's calls as they were made, in order.

A :class:`ReplaySource` is a recording opened for replay: an rtff ``.rrd`` recording with the
estimator's inputs (:class:`hardware.recorded.rrd.RrdFrames`) or an episode of a LeRobot
demonstration dataset (:class:`hardware.recorded.dataset.DatasetFrames`). It yields one
:class:`EstimatorCall` per recorded call of the estimator: the frame, the arm states, the time
and the target the estimator was given, and, where the source holds it, what it returned.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from hardware.interfaces import DualArmState, RgbdFrame


class RecordingError(ValueError):
    """A recording that cannot be replayed: missing, of another kind, or without frames."""


@dataclass(frozen=True)
class RunEstimate:
    """What the recorded run's estimator returned for a call.

    Attributes:
        vertices: (N, 3) the estimate ``V̂`` in Σw, m; None when the call yielded no estimate.
    """

    vertices: np.ndarray | None


@dataclass(frozen=True)
class EstimatorCall:
    """One recorded call of the fabric-state estimator.

    Attributes:
        index: the call's position in the recording, from 0.
        time_s: the time the estimator was called at, s (sim time in simulation).
        frame: the RGB-D frame it was given.
        arms: the arm states it was given.
        target: (N, 3) the target mesh ``V*`` it was given, m.
        run_estimate: what the run's estimator returned; None where the source does not hold
            it (a demonstration dataset).
    """

    index: int
    time_s: float
    frame: RgbdFrame
    arms: DualArmState
    target: np.ndarray
    run_estimate: RunEstimate | None


@runtime_checkable
class ReplaySource(Protocol):
    """A recording opened for replay.

    Attributes:
        path: the file or folder it was read from.
        description: what it is, for messages (``rtff recording``, ``LeRobot dataset episode 0``).
        config_text: the resolved config of the run that made it, as YAML (JSON is YAML too).
        pad_radius_m: the cell's pad radius, m (the segmenter masks the pads out).
        seed: the run's seed (an estimator with noise draws from it).
        holds_estimates: whether its calls carry :attr:`EstimatorCall.run_estimate`.
    """

    path: Path
    description: str
    config_text: str
    pad_radius_m: float
    seed: int
    holds_estimates: bool

    def __len__(self) -> int:
        """The number of recorded calls."""

    def calls(self) -> Iterator[EstimatorCall]:
        """The recorded calls, in order (each iteration starts from the first)."""
