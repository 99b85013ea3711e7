"""The emulated CAN cell (``cell.type: can-emulated``): the simulator behind the real cell's bus.

Everything a real CAN cell does, without a robot: the tree drives a :class:`CanDualArm` on the
wall clock, whose frames cross an in-process bus (python-can's ``virtual`` interface, or a
``socketcan`` ``vcan`` device where the kernel has one: nothing leaves the machine) to a
:class:`ControllerEmulator` that runs the simulated world, pads and impedance law at 500 Hz on
its own thread. The camera is the simulated camera, rendered from the emulator's world under its
lock and stamped on the cell's clock; ground truth is offered as for the simulated cell.

``bus_faults`` injects seeded faults on the bus (:mod:`hardware.real.can.bus_faults`): frame
loss, corruption, delay and reordering, a stopped heartbeat, bus-off and error-passive between
the host and the bus, and a fault code or an e-stop raised by the emulated controller.
"""

from __future__ import annotations

import contextlib
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hardware.cell import CellConfig, EpisodeStart
from hardware.interfaces import DualArm, PadController, PanelGeometry, RgbdCamera
from hardware.real.can.bridge import CanDualArm, CanLinkConfig
from hardware.real.can.bus_faults import BusFaultConfig, ControllerEstop, ControllerFault, FaultyBus
from hardware.real.can.emulator import ControllerEmulator, EmulatorConfig, InjectedControllerFault
from hardware.real.can.protocol import FaultCode
from hardware.sim.camera import SceneSource, SimCamera
from hardware.sim.cell import SimCellConfig
from hardware.sim.world import SimWorld

_LOOPBACK_INTERFACES = ("virtual", "socketcan")


@CellConfig.register_subclass("can-emulated")
@dataclass(frozen=True)
class EmulatedCanCellConfig(SimCellConfig):
    """The simulated cell behind the CAN bus, on the wall clock (the sim cell's keys, plus these).

    Attributes:
        realtime: always true: the emulator runs on the wall clock.
        can: the host's link; its interface must stay on this machine (``virtual``, or
            ``socketcan`` on a ``vcan`` channel). A ``virtual`` channel gets a unique suffix per
            cell, so cells in one process never hear each other.
        emulator: the emulated controller's watchdogs and pacing.
        bus_faults: faults injected on the bus and in the controller (seeded by the task's seed).
    """

    realtime: bool = True
    can: CanLinkConfig = field(
        default_factory=lambda: CanLinkConfig(interface="virtual", channel="rtff-emulated")
    )
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)
    bus_faults: list[BusFaultConfig] = field(default_factory=list)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.realtime:
            raise ValueError("realtime: a can-emulated cell runs on the wall clock; keep it true")
        if self.faults:
            raise ValueError(
                "faults: the simulated sensors' faults apply to cell.type sim; a can-emulated "
                "cell injects its faults on the bus (bus_faults)"
            )
        link = self.can
        if link.interface not in _LOOPBACK_INTERFACES or (
            link.interface == "socketcan" and not link.channel.startswith("vcan")
        ):
            raise ValueError(
                f"can.interface: an emulated cell stays on this machine: 'virtual', or "
                f"'socketcan' on a vcan channel, got {link.interface!r} channel {link.channel!r}"
            )

    def build(  # noqa: D102
        self,
        panel: PanelGeometry,
        pad_controllers: tuple[PadController, PadController],
        control_rate_hz: float,
        seed: int,
    ) -> EmulatedCanCell:
        world = SimWorld(self.world_config(control_rate_hz, seed), panel, pad_controllers)
        return EmulatedCanCell(world, self, seed)


class EmulatedCanCell:
    """A :class:`~hardware.cell.Cell` whose arms are reached over CAN through the emulator.

    Args:
        world: the simulated world the emulator runs.
        config: the cell's config.
        seed: seed of the bus faults.
    """

    realtime = True

    def __init__(self, world: SimWorld, config: EmulatedCanCellConfig, seed: int) -> None:
        self.world = world
        self.config = config
        self.seed = seed
        self.pad_radius_m = world.config.physics.pad_radius_m
        self._t0 = time.monotonic()
        self._buses: list[Any] = []
        self.emulator: ControllerEmulator | None = None
        self.host_bus: FaultyBus | None = None
        self.bridge = CanDualArm(config.can, self.now, bus_factory=lambda: self.host_bus)
        self._camera = SimCamera(
            world.config.camera, _LockedScene(world.scene, self), seed=world.config.seed
        )
        self.observer = _LockedTruth(self)

    @property
    def arms(self) -> DualArm:  # noqa: D102
        return self.bridge

    @property
    def camera(self) -> RgbdCamera:  # noqa: D102
        return self._camera

    def now(self) -> float:  # noqa: D102
        return time.monotonic() - self._t0

    def start(self, episode: EpisodeStart) -> None:
        """Reset the world, start the emulator on a fresh bus and connect the bridge."""
        import can

        self.world.arms.connect()
        # compiling the physics' and the renderer's kernels holds the interpreter for seconds on
        # a cold cache: do it now, before any thread of the link runs
        self.world.step(self.world.config.physics.tick_s)
        self._camera.connect()
        self._camera.read()
        self.world.reset(seed=episode.seed, neckline_deg=episode.neckline_deg)
        link = self.config.can
        if link.interface == "virtual":
            channel = f"{link.channel}-{uuid.uuid4().hex[:12]}"
        else:
            channel = link.channel
        self._t0 = time.monotonic()
        controller_bus = can.Bus(interface=link.interface, channel=channel)
        self._buses.append(controller_bus)
        self.emulator = ControllerEmulator(
            self.world, controller_bus, self.now, self.config.emulator, self._injected()
        )
        self.emulator.start()
        host = can.Bus(interface=link.interface, channel=channel)
        self.host_bus = FaultyBus(host, self.config.bus_faults, self.now, self.seed)
        try:
            self.bridge.connect()
        except ConnectionError:
            self.close()
            raise

    def advance(self) -> None:
        """Nothing to do: the emulator's world moves on the wall clock."""

    def fault(self) -> str:
        """The link's latched fault, '' while it is healthy."""
        return self.bridge.fault()

    def report(self) -> dict[str, Any]:
        """The link's statistics and the emulator's, as plain values."""
        if self.emulator is None:
            return {}
        stats = self.emulator.stats
        return {
            "link": self.bridge.report_json(),
            "emulator": {
                "ticks": stats.ticks,
                "overruns": stats.overruns,
                "commands": stats.commands,
                "bad_frames": stats.bad_frames,
                "fault": stats.fault,
                "fault_at_s": stats.fault_at_s,
            },
            "injected": self.host_bus.counts if self.host_bus is not None else {},
        }

    def close(self) -> None:
        """Lift the pads through the bus, stop the emulator, close the buses."""
        try:
            self.bridge.disconnect()
        finally:
            if self.emulator is not None:
                self.emulator.stop()
            for bus in self._buses:
                bus.shutdown()
            self._buses.clear()
            self.world.arms.disconnect()
            self._camera.disconnect()

    def _injected(self) -> list[InjectedControllerFault]:
        injected = []
        for fault in self.config.bus_faults:
            if isinstance(fault, ControllerFault):
                injected.append(InjectedControllerFault(fault, fault.code))
            elif isinstance(fault, ControllerEstop):
                injected.append(InjectedControllerFault(fault, int(FaultCode.ESTOP), estop=True))
        return injected

    @property
    def lock(self):
        """The emulator's lock over the world (a no-op context before it starts)."""
        return self.emulator.lock if self.emulator is not None else contextlib.nullcontext()


class _LockedScene:
    """The world's scene, read under the emulator's lock, at the cell's time."""

    def __init__(self, scene: SceneSource, cell: EmulatedCanCell) -> None:
        self._scene = scene
        self._cell = cell

    @property
    def time(self) -> float:
        return self._cell.now()

    @property
    def revision(self) -> int:
        with self._cell.lock:
            return self._scene.revision

    def meshes(self):
        with self._cell.lock:
            return self._scene.meshes()

    def static_meshes(self):
        return self._scene.static_meshes()


class _LockedTruth:
    """The world's ground truth, read under the emulator's lock."""

    def __init__(self, cell: EmulatedCanCell) -> None:
        self._cell = cell

    def vertices(self) -> np.ndarray:
        with self._cell.lock:
            return self._cell.world.truth.vertices()

    def pad_poses(self) -> np.ndarray:
        with self._cell.lock:
            return self._cell.world.truth.pad_poses()
