"""The simulated cell (``cell.type: sim``): a :class:`~hardware.sim.world.SimWorld` as a Cell.

The default cell everything runs and is tested on. Its clock is sim time: :meth:`SimCell.advance`
steps the physics by one control period, so an episode is a pure function of its config. Ground
truth (the true mesh, the pads' true poses) is its :attr:`SimCell.observer`.

With ``realtime: true`` the same simulation is paced by the wall clock, as a real cell is: the
runtime sleeps to each period's deadline, measures overruns and runs the estimator on its own
thread. That exercises the real-time path (timing, the estimator thread, estimate ages) without
a robot; results then depend on the machine's speed and are not reproducible bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hardware.cell import CellConfig, EpisodeStart, GroundTruthObserver
from hardware.interfaces import DualArm, PadController, PanelGeometry, RgbdCamera
from hardware.sim.camera import CameraConfig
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
    """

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
        return SimCell(world, self.realtime)


class SimCell:
    """A :class:`~hardware.sim.world.SimWorld` behind the :class:`~hardware.cell.Cell` protocol.

    Args:
        world: the simulated world.
        realtime: whether the runtime paces it by the wall clock.
    """

    def __init__(self, world: SimWorld, realtime: bool = False) -> None:
        self.world = world
        self.realtime = realtime
        self.pad_radius_m = world.config.physics.pad_radius_m

    @property
    def arms(self) -> DualArm:  # noqa: D102
        return self.world.arms

    @property
    def camera(self) -> RgbdCamera:  # noqa: D102
        return self.world.camera

    @property
    def observer(self) -> GroundTruthObserver:  # noqa: D102
        return self.world.truth

    def start(self, episode: EpisodeStart) -> None:  # noqa: D102
        self.world.reset(seed=episode.seed, neckline_deg=episode.neckline_deg)
        self.world.arms.connect()
        self.world.camera.connect()

    def now(self) -> float:  # noqa: D102
        return self.world.time

    def advance(self) -> None:  # noqa: D102
        self.world.step()

    def close(self) -> None:  # noqa: D102
        self.world.arms.disconnect()
        self.world.camera.disconnect()
