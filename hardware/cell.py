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

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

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
    """Base of the cell choices; ``type`` in the config names the registered kind."""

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
class CameraDriverConfig(draccus.ChoiceRegistry):
    """Base of a real cell's camera drivers; ``type`` names the registered kind.

    A driver package registers its kind (``@CameraDriverConfig.register_subclass("realsense")``)
    and builds its :class:`~hardware.interfaces.RgbdCamera`, in metres on the table's frame.
    """

    def build(self) -> RgbdCamera:
        """The camera this config describes (not yet connected)."""
        raise NotImplementedError(f"{type(self).__name__} does not implement build()")
