"""A cell: the arms, the camera and the clock the runtime ticks the tree on, and its config choice.

A :class:`Cell` is what the application's runtime loop runs: a simulated one steps its own
clock deterministically (``realtime`` is False and :meth:`Cell.advance` steps the physics by one
control period), a real one lives on the wall clock (``realtime`` is True and
:meth:`Cell.advance` returns at once: time passes by itself). Ground truth is offered only by a
simulated cell, through :attr:`Cell.observer`; nothing that is to run on a robot may read it.

Kinds of cell register themselves on :class:`CellConfig` (a draccus choice type, like LeRobot's
configs): ``@CellConfig.register_subclass("sim")``. The config tree selects one with
``cell.type``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import draccus
import numpy as np

from hardware.interfaces import DualArm, PadController, PanelGeometry, RgbdCamera


@runtime_checkable
class GroundTruthObserver(Protocol):
    """Privileged state of a simulated cell, for metrics and the oracle estimator only."""

    def vertices(self) -> np.ndarray:
        """(N, 3) true panel mesh in Σw, in the template's vertex order, m."""

    def pad_poses(self) -> np.ndarray:
        """(2, 4) true ``(x, y, z, yaw)`` of the left and right pad, m and rad."""


@dataclass(frozen=True)
class EpisodeStart:
    """How a cell's episode begins.

    Attributes:
        seed: seed of the random wrinkled start and of the cell's noise.
        neckline_deg: neckline orientation of the wrinkled start, degrees.
    """

    seed: int = 0
    neckline_deg: float = 0.0


@runtime_checkable
class Cell(Protocol):
    """The hardware one episode runs on.

    Attributes:
        arms: both arms.
        camera: the top-down RGB-D camera.
        observer: ground truth (simulated cells only), else None.
        realtime: True if the cell runs on the wall clock.
        pad_radius_m: radius of the pads seen from above, m (perception masks them out).
    """

    arms: DualArm
    camera: RgbdCamera
    observer: GroundTruthObserver | None
    realtime: bool
    pad_radius_m: float

    def start(self, episode: EpisodeStart) -> None:
        """Begin an episode (a simulated cell resets its world) and connect the hardware."""

    def now(self) -> float:
        """The cell's time, s (sim time in simulation)."""

    def advance(self) -> None:
        """End the current control period (simulation: step the physics by one period)."""

    def fault(self) -> str:
        """A fault the hardware reports of itself (a lost link, a controller fault), '' if none."""

    def report(self) -> dict[str, Any]:
        """What the cell measured of itself, as plain values ({} when nothing: the simulator)."""

    def close(self) -> None:
        """Disconnect the hardware."""


@dataclass(frozen=True)
class CellConfig(draccus.ChoiceRegistry):
    """Base of the cell choices; ``type`` in the config names the registered kind.

    Attributes:
        has_ground_truth: whether the cells of this kind offer a :class:`GroundTruthObserver`
            (a class constant: a simulated cell's kinds say True), so what needs the true mesh
            can refuse a cell before it is built.
    """

    has_ground_truth: ClassVar[bool] = False

    def build(
        self,
        panel: PanelGeometry,
        pad_controllers: tuple[PadController, PadController],
        control_rate_hz: float,
        seed: int,
    ) -> Cell:
        """The cell this config describes.

        Args:
            panel: the panel's geometry (a simulated cell builds its cloth from it).
            pad_controllers: the low-level pad laws (a simulated cell runs them itself).
            control_rate_hz: the tree's tick rate, Hz.
            seed: seed of the cell's noise.
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement build()")


@dataclass(frozen=True)
class CameraPose:
    """A camera's pose in the table frame Σw: what ``rtff calibrate-camera`` measures and writes.

    The camera frame is the optical one (x right, y down in the image, z along the optical axis).

    Attributes:
        position_m: (3,) the optical centre in Σw, metres.
        rotation_vector_rad: (3,) the camera-to-world rotation as an axis-angle vector (its
            direction the axis, its norm the angle in radians), as OpenCV's ``rvec``.
    """

    position_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    rotation_vector_rad: tuple[float, float, float] = (math.pi, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("position_m", "rotation_vector_rad"):
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != 3 or not all(math.isfinite(v) for v in values):
                raise ValueError(f"{name} must be 3 finite numbers, got {getattr(self, name)}")
            object.__setattr__(self, name, values)

    @property
    def camera_to_world(self) -> np.ndarray:
        """(4, 4) homogeneous transform from the camera frame to Σw."""
        pose = np.eye(4)
        pose[:3, :3] = _rotation_matrix(np.asarray(self.rotation_vector_rad))
        pose[:3, 3] = self.position_m
        return pose

    @classmethod
    def from_matrix(cls, camera_to_world: np.ndarray) -> CameraPose:
        """The pose of a (4, 4) camera-to-world transform (its rotation part must be proper)."""
        transform = np.asarray(camera_to_world, dtype=float)
        if transform.shape != (4, 4):
            raise ValueError(f"camera_to_world must be 4x4, got {transform.shape}")
        rotation = transform[:3, :3]
        if (
            not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6)
            or np.linalg.det(rotation) <= 0
        ):
            raise ValueError("camera_to_world's rotation must be orthonormal with determinant +1")
        return cls(tuple(transform[:3, 3].tolist()), tuple(_rotation_vector(rotation).tolist()))


def _rotation_matrix(vector: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: the rotation matrix of an axis-angle vector."""
    angle = float(np.linalg.norm(vector))
    if angle < 1e-12:
        return np.eye(3)
    x, y, z = vector / angle
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def _rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """The axis-angle vector of a rotation matrix (angle in [0, π])."""
    cosine = float(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cosine)
    if angle < 1e-12:
        return np.zeros(3)
    if math.pi - angle < 1e-6:
        # near a half turn the skew part vanishes: the axis is the dominant column of (R + I) / 2
        symmetric = (rotation + np.eye(3)) / 2.0
        axis = symmetric[:, int(np.argmax(np.diag(symmetric)))]
        return angle * axis / np.linalg.norm(axis)
    skew = np.array(
        [
            rotation[2, 1] - rotation[1, 2],
            rotation[0, 2] - rotation[2, 0],
            rotation[1, 0] - rotation[0, 1],
        ]
    )
    return angle * skew / (2.0 * math.sin(angle))


@dataclass(frozen=True)
class CameraDriverConfig(draccus.ChoiceRegistry):
    """Base of a real cell's camera drivers; ``type`` names the registered kind.

    A driver package registers its kind (``@CameraDriverConfig.register_subclass("realsense")``)
    and builds its :class:`~hardware.interfaces.RgbdCamera`, in metres on the table's frame.

    Attributes:
        pose: the camera's pose in Σw, as ``rtff calibrate-camera`` writes it; None until the
            camera is calibrated (a driver then refuses to deliver frames to perception).
    """

    pose: CameraPose | None = None

    def build(self, clock: Callable[[], float] = time.monotonic) -> RgbdCamera:
        """The camera this config describes (not yet connected).

        Args:
            clock: the clock its frames' timestamps are on, s (a cell passes its ``now``).
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement build()")
