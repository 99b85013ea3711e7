"""Seeded sensor faults of the simulated cell (``cell.faults``), between the world and the tree.

Each entry of ``cell.faults`` is a typed fault (a draccus choice, ``type`` names its kind) active
for a window of sim time (:class:`~hardware.faults.FaultWindow`: ``start_s``, ``duration_s``;
null lasts to the end)::

    cell:
      faults:
        - {type: camera_drop, start_s: 5.0, duration_s: 0.2}
        - {type: force_spike, start_s: 8.0, duration_s: 0.1, side: left, force_n: 40.0}

The kinds, and what a real driver would deliver in their place:

* ``camera_drop``: no new frame. :meth:`~hardware.interfaces.RgbdCamera.read` returns the latest
  frame the driver has, so the camera returns the last frame delivered before the drop, its
  timestamp unchanged (the frame ages).
* ``camera_freeze``: a hung pipeline repeating its buffer: the last frame's image, stamped with
  the current time.
* ``depth_holes``: missing depth returns over the panel: ``holes`` discs of ``radius_px`` on
  pixels where the camera sees the fabric, set to 0 (no return, as the sensor model does) or NaN
  (as some drivers report it); their places are drawn anew for every frame from (seed, fault,
  sim time).
* ``arm_nan``: a corrupt reading: NaN in one arm's ``force``, ``position`` or ``orientation``.
* ``force_spike``: ``force_n`` added to one arm's measured ``F_z`` (a collision, a sensor glitch).
* ``arm_silent``: one arm stops reporting: its last state is returned again, timestamp unchanged.

The arm's physics is untouched by a fault (a silent or corrupt arm still obeys commands); only
what the tree reads changes. Without faults the cell hands out the world's own camera and arms, so
a run without ``cell.faults`` is the run it always was, bit for bit; with faults, the devices are
read exactly as often as without, so a run is identical to the fault-free one until the first
fault begins.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import draccus
import numpy as np

from hardware.faults import FaultWindow
from hardware.interfaces import (
    ARM_SIDES,
    ArmState,
    ConnectionContext,
    DualArm,
    DualArmCommand,
    DualArmState,
    RgbdCamera,
    RgbdFrame,
)

_TIME_QUANTUM_S = 1e-6  # sim times closer than this draw the same holes


@dataclass(frozen=True)
class SensorFaultConfig(FaultWindow, draccus.ChoiceRegistry):
    """Base of the simulated cell's sensor faults; ``type`` names the registered kind."""


@SensorFaultConfig.register_subclass("camera_drop")
@dataclass(frozen=True)
class CameraDrop(SensorFaultConfig):
    """The camera delivers no new frame: its last frame is returned again, ageing."""


@SensorFaultConfig.register_subclass("camera_freeze")
@dataclass(frozen=True)
class CameraFreeze(SensorFaultConfig):
    """The camera repeats its last frame's image with new timestamps."""


@SensorFaultConfig.register_subclass("depth_holes")
@dataclass(frozen=True)
class DepthHoles(SensorFaultConfig):
    """Seeded random holes in the depth image over the panel.

    Attributes:
        holes: number of holes per frame.
        radius_px: radius of each hole, pixels.
        fill: the depth of a hole: ``zero`` (no return) or ``nan``.
    """

    holes: int = 20
    radius_px: float = 12.0
    fill: str = "zero"

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.holes, bool) or self.holes < 1:
            raise ValueError(f"holes must be an integer >= 1, got {self.holes!r}")
        if not (np.isfinite(self.radius_px) and self.radius_px > 0):
            raise ValueError(f"radius_px must be finite and > 0, got {self.radius_px}")
        if self.fill not in ("zero", "nan"):
            raise ValueError(f"fill must be 'zero' or 'nan', got {self.fill!r}")

    def punch(self, frame: RgbdFrame, fabric: np.ndarray, rng: np.random.Generator) -> RgbdFrame:
        """``frame`` with this fault's holes, centred on pixels where ``fabric`` is True."""
        rows, cols = np.nonzero(fabric)
        if len(rows) == 0:
            return frame
        picks = rng.integers(0, len(rows), self.holes)
        depth = frame.depth.copy()
        fill = np.float32(0.0 if self.fill == "zero" else np.nan)
        reach = int(np.floor(self.radius_px))
        height, width = depth.shape
        for row, col in zip(rows[picks], cols[picks], strict=True):
            top, bottom = max(row - reach, 0), min(row + reach + 1, height)
            left, right = max(col - reach, 0), min(col + reach + 1, width)
            v, u = np.ogrid[top:bottom, left:right]
            patch = depth[top:bottom, left:right]  # a view: filling it fills the copy
            patch[(v - row) ** 2 + (u - col) ** 2 <= self.radius_px**2] = fill
        return replace(frame, depth=depth)


def _side(side: str) -> None:
    if side not in ARM_SIDES:
        raise ValueError(f"side must be one of {', '.join(ARM_SIDES)}, got {side!r}")


@dataclass(frozen=True)
class ArmFaultConfig(SensorFaultConfig):
    """A fault of one arm's reports.

    Attributes:
        side: the arm, ``left`` or ``right``.
    """

    side: str = "left"

    def __post_init__(self) -> None:
        super().__post_init__()
        _side(self.side)


@SensorFaultConfig.register_subclass("arm_nan")
@dataclass(frozen=True)
class ArmNaN(ArmFaultConfig):
    """NaN in one arm's reported force or pose.

    Attributes:
        signal: which reading is corrupt: ``force``, ``position`` or ``orientation``.
    """

    signal: str = "force"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.signal not in ("force", "position", "orientation"):
            raise ValueError(
                f"signal must be 'force', 'position' or 'orientation', got {self.signal!r}"
            )

    def corrupt(self, state: ArmState) -> ArmState:
        """A copy of ``state`` with its ``signal`` all NaN.

        :class:`~hardware.interfaces.ArmState` refuses non-finite values when it is built; a
        driver that fills a state's arrays in place, as this does, can still hand one over.
        """
        corrupt = replace(state, **{self.signal: getattr(state, self.signal).copy()})
        getattr(corrupt, self.signal)[:] = np.nan
        return corrupt


@SensorFaultConfig.register_subclass("force_spike")
@dataclass(frozen=True)
class ForceSpike(ArmFaultConfig):
    """A spike on one arm's measured vertical force.

    Attributes:
        force_n: added to the measured ``F_z``, N.
    """

    force_n: float = 40.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (np.isfinite(self.force_n) and self.force_n > 0):
            raise ValueError(f"force_n must be finite and > 0, got {self.force_n}")

    def corrupt(self, state: ArmState) -> ArmState:
        """``state`` with ``force_n`` more ``F_z``."""
        return replace(state, force=state.force + np.array([0.0, 0.0, self.force_n]))


@SensorFaultConfig.register_subclass("arm_silent")
@dataclass(frozen=True)
class ArmSilent(ArmFaultConfig):
    """One arm stops reporting: its last state is returned again, its timestamp unchanged."""


class FaultyCamera(ConnectionContext):
    """A camera behind the camera faults of a list (an :class:`~hardware.interfaces.RgbdCamera`).

    Args:
        camera: the simulated camera.
        faults: all of the cell's faults (those of other devices are ignored).
        clock: the sim time, s.
        fabric_mask: (H, W) bool of the pixels where the camera sees the fabric now (ground truth).
        seed: seed of the holes.
    """

    def __init__(
        self,
        camera: RgbdCamera,
        faults: Sequence[SensorFaultConfig],
        clock: Callable[[], float],
        fabric_mask: Callable[[], np.ndarray],
        seed: int,
    ) -> None:
        self.camera = camera
        self.faults = tuple(faults)
        self.clock = clock
        self.fabric_mask = fabric_mask
        self.seed = int(seed)
        self.last: RgbdFrame | None = None

    def connect(self) -> None:  # noqa: D102
        self.camera.connect()

    def is_connected(self) -> bool:  # noqa: D102
        return self.camera.is_connected()

    def disconnect(self) -> None:  # noqa: D102
        self.camera.disconnect()

    def reset(self) -> None:
        """Forget the last frame (start of an episode)."""
        self.last = None

    def read(self) -> RgbdFrame:
        """The frame the faults active now let through (see the module)."""
        now = self.clock()
        active = [fault for fault in self.faults if fault.active(now)]
        kinds = {type(fault) for fault in active}
        if self.last is not None and CameraDrop in kinds:
            return self.last
        if self.last is not None and CameraFreeze in kinds:
            frame = replace(self.last, timestamp=now)
        else:
            frame = self.camera.read()
            for index, fault in enumerate(self.faults):
                if isinstance(fault, DepthHoles) and fault.active(now):
                    rng = np.random.default_rng((self.seed, index, round(now / _TIME_QUANTUM_S)))
                    frame = fault.punch(frame, self.fabric_mask(), rng)
        self.last = frame
        return frame


class FaultyDualArm(ConnectionContext):
    """Both arms behind the arm faults of a list (a :class:`~hardware.interfaces.DualArm`).

    Args:
        arms: the simulated arms.
        faults: all of the cell's faults (those of other devices are ignored).
        clock: the sim time, s.
    """

    def __init__(
        self, arms: DualArm, faults: Sequence[SensorFaultConfig], clock: Callable[[], float]
    ) -> None:
        self.arms = arms
        self.faults = tuple(fault for fault in faults if isinstance(fault, ArmFaultConfig))
        self.clock = clock
        self.last: dict[str, ArmState] = {}

    def connect(self) -> None:  # noqa: D102
        self.arms.connect()

    def is_connected(self) -> bool:  # noqa: D102
        return self.arms.is_connected()

    def disconnect(self) -> None:  # noqa: D102
        self.arms.disconnect()

    def reset(self) -> None:
        """Forget the last reports (start of an episode)."""
        self.last = {}

    def read(self) -> DualArmState:
        """Both arms' states as the faults active now let them through (see the module)."""
        state = self.arms.read()
        now = self.clock()
        reports = {}
        for side in ARM_SIDES:
            report = state.side(side)
            active = [f for f in self.faults if f.side == side and f.active(now)]
            if side in self.last and any(isinstance(f, ArmSilent) for f in active):
                report = self.last[side]
            else:
                for fault in active:
                    if not isinstance(fault, ArmSilent):
                        report = fault.corrupt(report)
            reports[side] = self.last[side] = report
        return DualArmState(**reports)

    def send(self, command: DualArmCommand) -> None:  # noqa: D102
        self.arms.send(command)
