"""The real dual-arm cell over CAN (``cell.type: can``): the arm controller on a CAN bus.

The arms are a :class:`~hardware.real.can.bridge.CanDualArm` on the configured python-can
interface and channel (``socketcan``, ``pcan``, ``kvaser``, ``slcan``, ``vector``, ...), the
camera is a registered camera driver (``cell.camera.type``), and the cell lives on the wall
clock: the runtime ticks the tree at the control rate and runs the estimator on its own thread.
The low-level controller on the other side of the bus must implement what the emulator
(:mod:`hardware.real.can.emulator`) does; the README's "Running on a real cell" says what.
A real cell has no ground truth: metrics need the simulator, and the oracle estimator is refused.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from hardware.cell import CameraDriverConfig, CellConfig, EpisodeStart
from hardware.interfaces import DualArm, PadController, PanelGeometry, RgbdCamera
from hardware.real.can.bridge import CanDualArm, CanLinkConfig


@CellConfig.register_subclass("can")
@dataclass(frozen=True)
class CanCellConfig(CellConfig):
    """A real cell: the arm controller over CAN and a camera driver.

    Attributes:
        can: the CAN link (interface, channel, bitrate, watchdog limits).
        camera: the top-down RGB-D camera's driver (``type`` names a registered kind); it must
            be given, and calibrated (``camera.pose``), before the cell is built. Neither is
            demanded of the config itself, so that ``rtff calibrate-camera`` can read and
            write the file of a camera that has no pose yet.
        pad_radius_m: radius of the pads seen from above, m (perception masks them out).
    """

    can: CanLinkConfig = field(default_factory=CanLinkConfig)
    camera: CameraDriverConfig | None = None
    pad_radius_m: float = 0.03

    def __post_init__(self) -> None:
        if not (math.isfinite(self.pad_radius_m) and self.pad_radius_m > 0):
            raise ValueError(f"pad_radius_m must be finite and > 0, got {self.pad_radius_m}")

    def build(
        self,
        panel: PanelGeometry,
        pad_controllers: tuple[PadController, PadController],
        control_rate_hz: float,
        seed: int,
    ) -> CanCell:
        """The cell, its camera not yet connected (see :meth:`CellConfig.build`).

        Raises:
            ValueError: no camera driver is configured, or the camera is not calibrated.
        """
        if self.camera is None:
            known = sorted(CameraDriverConfig.get_known_choices())
            raise ValueError(
                "camera: a real CAN cell needs a camera driver (camera.type); registered: "
                + (", ".join(known) if known else "none (no camera driver is installed)")
            )
        if self.camera.pose is None:
            raise ValueError(
                "camera.pose: the camera is not calibrated; run `rtff calibrate-camera`, which "
                "writes its pose into the cell's config"
            )
        return CanCell(self)


class CanCell:
    """A :class:`~hardware.cell.Cell` of real hardware: CAN arms and a camera on the wall clock.

    The pads' impedance law runs on the controller, not here, so the cell ignores the pad laws it
    is built with.

    Args:
        config: the cell's config (its camera is built here, its frames on the cell's clock).
    """

    realtime = True
    observer = None

    def __init__(self, config: CanCellConfig) -> None:
        self.config = config
        self.pad_radius_m = config.pad_radius_m
        self._t0 = time.monotonic()
        self._arms = CanDualArm(config.can, self.now)
        self._camera = config.camera.build(self.now)

    @property
    def arms(self) -> DualArm:  # noqa: D102
        return self._arms

    @property
    def camera(self) -> RgbdCamera:  # noqa: D102
        return self._camera

    def now(self) -> float:  # noqa: D102
        return time.monotonic() - self._t0

    def start(self, episode: EpisodeStart) -> None:
        """Connect the camera and the arms (the panel lies as the operator left it)."""
        self._t0 = time.monotonic()
        self._camera.connect()
        try:
            self._arms.connect()
        except ConnectionError:
            self._camera.disconnect()
            raise

    def advance(self) -> None:
        """Nothing to do: time passes by itself."""

    def fault(self) -> str:  # noqa: D102
        return self._arms.fault()

    def report(self) -> dict[str, Any]:  # noqa: D102
        return {"link": self._arms.report_json()} if self._arms.is_connected() else {}

    def close(self) -> None:
        """Lift the pads, stop the link, disconnect the camera."""
        try:
            self._arms.disconnect()
        finally:
            self._camera.disconnect()
