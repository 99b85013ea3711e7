"""The recorded-frames camera: an :class:`~hardware.interfaces.RgbdCamera` that replays a recording.

:class:`RecordedCamera` returns the frames of a :class:`~hardware.recorded.records.ReplaySource`
one per :meth:`~RecordedCamera.read`, in order, and keeps the call each frame came from
(:attr:`RecordedCamera.last_call`: the arm states, time and target recorded with it). After the
last frame a read raises :class:`EndOfRecordingError`. A config names it as the camera driver
``recorded`` (:class:`RecordedCameraConfig`), with the recording's path.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from hardware.cell import CameraDriverConfig
from hardware.interfaces import ConnectionContext, RgbdFrame
from hardware.recorded.records import EstimatorCall, RecordingError, ReplaySource


class EndOfRecordingError(RecordingError):
    """Every frame of the recording has been read."""


def open_recording(path: str | Path, episode: int = 0) -> ReplaySource:
    """The replay source of ``path``: a folder is a LeRobot dataset, a file an rtff recording.

    Args:
        path: an ``.rrd`` file (``rtff run --record`` with ``recording.frames``) or a dataset
            folder (``rtff collect-demos --out``).
        episode: the dataset's episode to replay (ignored for a recording).

    Raises:
        RecordingError: the path is missing or holds nothing to replay (one line saying why).
    """
    path = Path(path)
    if path.is_dir():
        from hardware.recorded.dataset import DatasetFrames

        return DatasetFrames(path, episode)
    from hardware.recorded.rrd import RrdFrames

    return RrdFrames(path)


class RecordedCamera(ConnectionContext):
    """Replays a recording's frames in order; implements :class:`~hardware.interfaces.RgbdCamera`.

    Connecting starts from the first frame again.

    Args:
        source: the recording.
        pose: a camera-to-world transform that replaces the recorded one (a newer
            calibration), or None to keep the recorded pose.
    """

    def __init__(self, source: ReplaySource, pose: np.ndarray | None = None) -> None:
        self.source = source
        self.pose = pose
        self.last_call: EstimatorCall | None = None
        self._calls: Iterator[EstimatorCall] | None = None

    def connect(self) -> None:  # noqa: D102
        if self._calls is None:
            self._calls = self.source.calls()
            self.last_call = None

    def is_connected(self) -> bool:  # noqa: D102
        return self._calls is not None

    def disconnect(self) -> None:  # noqa: D102
        self._calls = None

    def read(self) -> RgbdFrame:
        """The next recorded frame.

        Raises:
            RecordingError: the camera is not connected.
            EndOfRecordingError: every frame has been read.
        """
        if self._calls is None:
            raise RecordingError(f"the recorded camera of {self.source.path} is not connected")
        call = next(self._calls, None)
        if call is None:
            raise EndOfRecordingError(
                f"end of {self.source.description} {self.source.path}: all {len(self.source)} "
                "frames were read"
            )
        self.last_call = call
        if self.pose is not None:
            return replace(call.frame, camera_to_world=self.pose)
        return call.frame


@CameraDriverConfig.register_subclass("recorded")
@dataclass(frozen=True)
class RecordedCameraConfig(CameraDriverConfig):
    """A camera that replays recorded frames (for perception offline, not for driving arms).

    Attributes:
        path: an ``.rrd`` recording made with ``recording.frames``, or a demonstration dataset
            folder.
        episode: the dataset's episode to replay (ignored for a recording).
        pose: (the base's) the camera's pose in Σw, replacing the recorded one; None keeps the
            recorded pose.
    """

    path: Path | None = None
    episode: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.episode, bool) or not isinstance(self.episode, int) or self.episode < 0:
            raise ValueError(f"episode must be an integer >= 0, got {self.episode!r}")

    def build(self, clock: Callable[[], float] = time.monotonic) -> RecordedCamera:
        """The camera replaying :attr:`path` (not yet connected).

        Args:
            clock: not used: a replay keeps the timestamps it recorded.

        Raises:
            ValueError: no path is set.
            RecordingError: the path holds nothing to replay.
        """
        if self.path is None:
            raise ValueError("camera.path: name the recording or dataset to replay")
        pose = None if self.pose is None else self.pose.camera_to_world
        return RecordedCamera(open_recording(self.path, self.episode), pose)
