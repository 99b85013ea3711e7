"""The simulated cell (``cell.type: sim``): a :class:`~hardware.sim.world.SimWorld` as a Cell.

The default cell everything runs and is tested on. Its clock is sim time: :meth:`SimCell.advance`
steps the physics by one control period, so an episode is a pure function of its config. Ground
truth (the true mesh, the pads' true poses) is its :attr:`SimCell.observer`.

With ``realtime: true`` the same simulation is paced by the wall clock, as a real cell is: the
runtime sleeps to each period's deadline, measures overruns and runs the estimator on its own
thread. That exercises the real-time path (timing, the estimator thread, estimate ages) without
a robot; results then depend on the machine's speed and are not reproducible bit for bit.

``faults`` injects seeded sensor faults between the simulation and the tree (see
:mod:`hardware.sim.faults`); without any, the cell hands out the world's own camera and arms.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from hardware.cell import CellConfig, EpisodeStart, GroundTruthObserver
from hardware.interfaces import DualArm, PadController, PanelGeometry, RgbdCamera
from hardware.sim.camera import CameraConfig
from hardware.sim.faults import FaultyCamera, FaultyDualArm, SensorFaultConfig
from hardware.sim.initial_states import InitialStateConfig
from hardware.sim.materials import load_material
from hardware.sim.physics import PhysicsConfig
from hardware.sim.shapes import ArmLinkGeometry
from hardware.sim.world import SimWorld, SimWorldConfig


@CellConfig.register_subclass("sim")
@dataclass(frozen=True)
class SimCellConfig(CellConfig):
    """The simulated dual-arm fabric table.

    Attributes:
        fabric: material preset name or a YAML file (see :mod:`hardware.sim.materials`).
        physics: cloth and pad simulation parameters.
        camera: the camera's intrinsics, pose, noise and shading.
        table_size: (x, y) extent of the table top centred on the origin, m.
        arm_bases: (x, y, z) of the left and right arm's base, m.
        arm_links: dimensions of the wrist and forearm shapes.
        initial_state: the random wrinkled-state generator.
        realtime: pace the simulation by the wall clock (see the module).
        faults: sensor faults to inject (:mod:`hardware.sim.faults`); none by default.
    """

    has_ground_truth: ClassVar[bool] = True

    fabric: str = "default"
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    table_size: tuple[float, float] = (1.6, 1.2)
    arm_bases: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (-0.5, -0.7, 0.55),
        (0.5, -0.7, 0.55),
    )
    arm_links: ArmLinkGeometry = field(default_factory=ArmLinkGeometry)
    initial_state: InitialStateConfig = field(default_factory=InitialStateConfig)
    realtime: bool = False
    faults: list[SensorFaultConfig] = field(default_factory=list)

    def __post_init__(self) -> None:
        try:
            load_material(self.fabric)
        except ValueError as error:  # it lists the presets
            raise ValueError(f"fabric: {error}") from None

    def world_config(self, control_rate_hz: float, seed: int) -> SimWorldConfig:
        """The world this cell simulates, ticking at ``control_rate_hz`` with noise ``seed``."""
        return SimWorldConfig(
            physics=self.physics,
            camera=self.camera,
            material=self.fabric,
            control_rate_hz=control_rate_hz,
            table_size=self.table_size,
            arm_bases=self.arm_bases,
            arm_links=self.arm_links,
            initial_state=self.initial_state,
            seed=seed,
        )

    def build(  # noqa: D102
        self,
        panel: PanelGeometry,
        pad_controllers: tuple[PadController, PadController],
        control_rate_hz: float,
        seed: int,
    ) -> SimCell:
        world = SimWorld(self.world_config(control_rate_hz, seed), panel, pad_controllers)
        return SimCell(world, self.realtime, self.faults)


class SimCell:
    """A :class:`~hardware.sim.world.SimWorld` behind the :class:`~hardware.cell.Cell` protocol.

    Args:
        world: the simulated world.
        realtime: whether the runtime paces it by the wall clock.
        faults: sensor faults to inject between the world and whoever reads the devices.
    """

    def __init__(
        self, world: SimWorld, realtime: bool = False, faults: Sequence[SensorFaultConfig] = ()
    ) -> None:
        self.world = world
        self.realtime = realtime
        self.pad_radius_m = world.config.physics.pad_radius_m
        self._faulty: tuple[FaultyDualArm, FaultyCamera] | None = None
        if faults:
            self._faulty = (
                FaultyDualArm(world.arms, faults, lambda: world.time),
                FaultyCamera(
                    world.camera,
                    faults,
                    lambda: world.time,
                    world.truth.fabric_mask,
                    world.config.seed,
                ),
            )

    @property
    def arms(self) -> DualArm:  # noqa: D102
        return self.world.arms if self._faulty is None else self._faulty[0]

    @property
    def camera(self) -> RgbdCamera:  # noqa: D102
        return self.world.camera if self._faulty is None else self._faulty[1]

    @property
    def observer(self) -> GroundTruthObserver:  # noqa: D102
        return self.world.truth

    def start(self, episode: EpisodeStart) -> None:  # noqa: D102
        self.world.reset(seed=episode.seed, neckline_deg=episode.neckline_deg)
        if self._faulty is not None:
            for device in self._faulty:
                device.reset()
        self.world.arms.connect()
        self.world.camera.connect()

    def now(self) -> float:  # noqa: D102
        return self.world.time

    def advance(self) -> None:  # noqa: D102
        self.world.step()

    def fault(self) -> str:
        """Never a fault: the simulated devices' faults are values the tree reads (``faults``)."""
        return ""

    def report(self) -> dict[str, Any]:
        """Nothing: the simulator measures nothing of itself."""
        return {}

    def close(self) -> None:  # noqa: D102
        self.world.arms.disconnect()
        self.world.camera.disconnect()
