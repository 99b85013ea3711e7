"""Replaying recorded frames: the estimator's calls of an rtff recording or a demonstration dataset.

* :mod:`hardware.recorded.schema`: where a recording made with ``recording.frames`` keeps the
  estimator's inputs and outputs (the writer, :mod:`app.recording`, uses the same names);
* :mod:`hardware.recorded.records`: the replayed calls (:class:`EstimatorCall`) and the
  :class:`ReplaySource` Protocol;
* :mod:`hardware.recorded.rrd` and :mod:`hardware.recorded.dataset`: the two sources;
* :mod:`hardware.recorded.camera`: the :class:`RecordedCamera` over a source, registered as the
  camera driver ``recorded``.

Importing the package is cheap: rerun and LeRobot are imported when a recording is read.
"""

from hardware.recorded.camera import (
    EndOfRecordingError,
    RecordedCamera,
    RecordedCameraConfig,
    open_recording,
)
from hardware.recorded.records import EstimatorCall, RecordingError, ReplaySource, RunEstimate

__all__ = [
    "EndOfRecordingError",
    "EstimatorCall",
    "RecordedCamera",
    "RecordedCameraConfig",
    "RecordingError",
    "ReplaySource",
    "RunEstimate",
    "open_recording",
]
