"""Reading the depth frames of a LeRobot demonstration dataset (``rtff collect-demos``) back.

A demonstration frame (one per 20 Hz control tick) stores the depth block-averaged down by the
dataset's ``depth.factor``, the 24-vector arm state and the target with the errors of the estimate
the policy saw (``observation.target_error``, target vertices first). It stores no colour:
:class:`DatasetFrames` gives each frame a black RGB image (so a segmenter falls back to depth
alone). The camera model is the episode's ``camera`` metadata (the intrinsics and pose of the
frames it was recorded from, simulated or calibrated); a dataset recorded before episodes carried
it falls back on the simulated camera of the resolved config in ``meta/rtff_config.json``. The
intrinsics are scaled to the stored resolution.

The frames are those of the policy's ticks, not of the estimator's calls, and the stored estimate
is the latest one at each tick (made from a full-resolution frame at the estimator's own rate),
so a dataset holds no estimates of its own frames to compare with.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from hardware.interfaces import ArmState, CameraIntrinsics, DualArmState, RgbdFrame
from hardware.recorded.records import EstimatorCall, RecordingError
from hardware.sim.camera import look_at

CONFIG_FILE = "meta/rtff_config.json"
EPISODES_FILE = "meta/rtff_episodes.jsonl"
DEPTH = "observation.depth"
STATE = "observation.state"
TARGET_ERROR = "observation.target_error"
"""The keys of the demonstration features this reader needs (:mod:`control.policies.mact.features`
defines them all)."""


class DatasetFrames:
    """One episode of a demonstration dataset's depth frames; a :class:`~.records.ReplaySource`.

    Args:
        root: the dataset's folder (``rtff collect-demos --out``).
        episode: the episode to replay.

    Raises:
        RecordingError: the folder is missing, not an rtff demonstration dataset, its camera is
            not described, or it has no such episode.
    """

    holds_estimates = False

    def __init__(self, root: str | Path, episode: int = 0) -> None:
        self.path = Path(root)
        if not self.path.is_dir():
            raise RecordingError(f"dataset {self.path} does not exist")
        config_file = self.path / CONFIG_FILE
        if not config_file.is_file():
            raise RecordingError(
                f"{self.path} is not an rtff demonstration dataset (no {CONFIG_FILE}; make one "
                "with rtff collect-demos)"
            )
        collection = json.loads(config_file.read_text())
        run = collection["run"]
        self.config_text = json.dumps(run, indent=1)
        self.seed = int(run["task"]["seed"])
        cell = run["cell"]
        episodes = [json.loads(line) for line in (self.path / EPISODES_FILE).open()]
        found = [line for line in episodes if line["episode_index"] == episode]
        if not found:
            raise RecordingError(
                f"{self.path} has no episode {episode} (it has {len(episodes)}: 0 to "
                f"{len(episodes) - 1})"
            )
        self.factor = int(collection["depth"]["factor"])
        if found[0].get("camera") is not None:
            self.intrinsics, self.camera_to_world = recorded_camera(found[0]["camera"], self.factor)
        elif cell.get("type") == "sim" and "camera" in cell:
            self.intrinsics, self.camera_to_world = stored_camera(cell["camera"], self.factor)
        else:
            raise RecordingError(
                f"{self.path}: episode {episode} records no camera model and its cell "
                f"({cell.get('type')!r}) has none in its config"
            )
        self.pad_radius_m = float(
            cell["physics"]["pad_radius_m"] if "physics" in cell else cell["pad_radius_m"]
        )
        self.episode = episode
        self.first_frame_time_s = float(found[0]["first_frame_time_s"])
        self.repo_id = str(collection["repo_id"])
        self.description = f"LeRobot dataset episode {episode}"
        self._length = int(found[0]["frames"])

    def __len__(self) -> int:
        return self._length

    def calls(self) -> Iterator[EstimatorCall]:  # noqa: D102
        from lerobot.datasets.lerobot_dataset import LeRobotDataset  # lerobot: only when read

        dataset = LeRobotDataset(self.repo_id, root=self.path, episodes=[self.episode])
        rows = dataset.hf_dataset.with_format("numpy")
        columns = ("frame_index", "episode_index", DEPTH, STATE, TARGET_ERROR)
        data = rows.select_columns(list(columns))[:]
        order = np.argsort(data["frame_index"][data["episode_index"] == self.episode])
        mine = np.flatnonzero(data["episode_index"] == self.episode)[order]
        height, width = self.intrinsics.height, self.intrinsics.width
        black = np.zeros((height, width, 3), np.uint8)
        for index, row in enumerate(mine):
            # the stored timestamps are float32: the frame's index is exact
            time_s = self.first_frame_time_s + int(data["frame_index"][row]) / dataset.fps
            frame = RgbdFrame(
                rgb=black,
                depth=np.asarray(data[DEPTH][row], dtype=np.float32).reshape(height, width),
                intrinsics=self.intrinsics,
                camera_to_world=self.camera_to_world,
                timestamp=time_s,
            )
            state = np.asarray(data[STATE][row], dtype=float)
            arms = DualArmState(
                ArmState.from_vector(state[:12], time_s), ArmState.from_vector(state[12:], time_s)
            )
            target = np.asarray(data[TARGET_ERROR][row], dtype=float)[:, :3]
            yield EstimatorCall(index, time_s, frame, arms, target, run_estimate=None)


def recorded_camera(camera: dict, factor: int) -> tuple[CameraIntrinsics, np.ndarray]:
    """The intrinsics of the stored depth and the camera's pose, from an episode's ``camera``.

    Args:
        camera: full-resolution ``width``, ``height``, ``fx``, ``fy``, ``cx``, ``cy`` and the
            (4, 4) ``camera_to_world`` (``app.demonstrations.camera_description``).
        factor: the dataset's depth factor.
    """
    full = CameraIntrinsics(
        int(camera["width"]),
        int(camera["height"]),
        float(camera["fx"]),
        float(camera["fy"]),
        float(camera["cx"]),
        float(camera["cy"]),
    )
    return _downsampled(full, factor), np.asarray(camera["camera_to_world"], dtype=float)


def _downsampled(full: CameraIntrinsics, factor: int) -> CameraIntrinsics:
    """The intrinsics of a depth image block-averaged by ``factor``.

    Stored pixel ``i`` lies at the centre of full-resolution pixels ``i f`` to ``i f + f - 1``,
    so ``fx' = fx / f`` and ``cx' = (cx - (f - 1) / 2) / f``.
    """
    shift = (factor - 1) / 2.0
    return CameraIntrinsics(
        full.width // factor,
        full.height // factor,
        full.fx / factor,
        full.fy / factor,
        (full.cx - shift) / factor,
        (full.cy - shift) / factor,
    )


def stored_camera(camera: dict, factor: int) -> tuple[CameraIntrinsics, np.ndarray]:
    """The intrinsics of the stored depth and the camera's pose, from a simulated camera's config.

    Args:
        camera: the config's ``cell.camera`` (width, height, fields of view, position, target,
            up).
        factor: the dataset's depth factor.
    """
    full = CameraIntrinsics.from_fov(
        int(camera["width"]), int(camera["height"]), camera["fov_x_deg"], camera["fov_y_deg"]
    )
    return _downsampled(full, factor), look_at(camera["position"], camera["target"], camera["up"])
