"""The simulated world: fabric physics, two arms and a top-down RGB-D camera on one sim clock.

:class:`SimWorld` is what the application runs instead of a robot. It offers exactly what a real
cell offers through the hardware interfaces, ``world.arms`` (a
:class:`~hardware.interfaces.DualArm`) and ``world.camera`` (an
:class:`~hardware.interfaces.RgbdCamera`), plus the sim-only controls ``reset`` and ``step``.
Privileged ground truth for data generation, oracle perception and evaluation lives apart, in
``world.truth`` (:class:`GroundTruth`): the true mesh, the pads' contact state, the clean depth and
the label image of the current camera view. Nothing from ``truth`` reaches the interface value
types.

Time: ``step()`` advances the physics by one control period (``1 / control_rate_hz``) and with it
the clock. Commands sent to the arms between steps act during the next step. Camera frames are
rendered on demand from the state at the current sim time and are deterministic for a seed.

What the camera sees: the table top, the fabric's upper surface (the physics' vertices are the
mid-surface, so the fabric is drawn half a thickness above them), each pad (a disc of the
physics' radius and height on its pose), a vertical wrist on top of it, and a forearm from the
wrist to the arm's base above the table edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hardware.interfaces import DualArm, PadController, PanelGeometry, RgbdCamera
from hardware.sim import shapes
from hardware.sim.arms import SimDualArm
from hardware.sim.camera import CameraConfig, SceneSource, SimCamera
from hardware.sim.initial_states import InitialStateConfig, random_wrinkled_state
from hardware.sim.materials import FabricMaterial, load_material
from hardware.sim.physics import FabricTablePhysics, PadContact, PadLimits, PhysicsConfig
from hardware.sim.render import LABEL_FABRIC
from hardware.sim.shapes import ArmLinkGeometry, SurfaceMesh


@dataclass(frozen=True)
class SimWorldConfig:
    """Everything that defines a simulated world except the panel's template mesh.

    Attributes:
        physics: cloth and pad simulation parameters.
        camera: the camera's intrinsics, pose, noise and shading.
        material: the fabric, as a :class:`~hardware.sim.materials.FabricMaterial`, a preset name
            or a YAML path (resolved on construction).
        control_rate_hz: rate of ``step()`` (the method's high-level loop runs at 20 Hz).
        table_size: (x, y) extent of the table top centred on the origin, metres.
        arm_bases: (x, y, z) of the left and right arm's base (where the forearm ends), metres.
        arm_links: dimensions of the wrist and forearm shapes.
        initial_state: the random wrinkled-state generator used by ``reset()``.
        seed: seed of the physics' sensor noise, the camera noise and random initial states.
    """

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    material: FabricMaterial | str = "default"
    control_rate_hz: float = 20.0
    table_size: tuple[float, float] = (1.6, 1.2)
    arm_bases: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (-0.5, -0.7, 0.55),
        (0.5, -0.7, 0.55),
    )
    arm_links: ArmLinkGeometry = field(default_factory=ArmLinkGeometry)
    initial_state: InitialStateConfig = field(default_factory=InitialStateConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "material", load_material(self.material))
        if not self.control_rate_hz > 0:
            raise ValueError(f"control_rate_hz must be > 0, got {self.control_rate_hz}")
        ticks = self.physics.low_level_rate_hz / self.control_rate_hz
        if abs(ticks - round(ticks)) > 1e-9 or round(ticks) < 1:
            raise ValueError(
                f"control_rate_hz {self.control_rate_hz} must divide the physics' low-level rate "
                f"{self.physics.low_level_rate_hz} Hz into whole ticks"
            )
        if len(self.table_size) != 2 or min(self.table_size) <= 0:
            raise ValueError(f"table_size must be two positive lengths, got {self.table_size}")
        bases = np.asarray(self.arm_bases, dtype=float)
        if bases.shape != (2, 3) or not np.isfinite(bases).all():
            raise ValueError(f"arm_bases must be two finite (x, y, z), got {self.arm_bases}")
        highest_wrist = self.physics.workspace_max[2] + self.physics.pad_height_m
        highest_wrist += self.arm_links.wrist_length
        if bases[:, 2].min() <= highest_wrist:
            raise ValueError(
                f"arm bases must lie above the highest wrist top ({highest_wrist:.3f} m), "
                f"got z = {bases[:, 2]}"
            )
        if not isinstance(self.seed, int | np.integer):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")

    @property
    def control_period_s(self) -> float:
        """Length of one ``step()``, seconds."""
        return 1.0 / self.control_rate_hz


class SimWorld:
    """The simulated cell: physics, arms and camera on one sim clock.

    Args:
        config: the world's configuration.
        template: the panel's template mesh (the simulated cloth is built from it).
        pad_controllers: the low-level laws of the left and right pad (e.g.
            ``control.impedance.ImpedanceController`` instances).
    """

    def __init__(
        self,
        config: SimWorldConfig,
        template: PanelGeometry,
        pad_controllers: tuple[PadController, PadController],
    ) -> None:
        self.config = config
        self.template = template
        self._physics = FabricTablePhysics(
            template, config.material, config.physics, pad_controllers, seed=config.seed
        )
        self._arms = SimDualArm(self._physics)
        self._revision = 0
        self._table = shapes.table(config.table_size)
        self._faces = np.ascontiguousarray(template.faces, dtype=np.int64)
        self._uv = np.ascontiguousarray(template.vertices[:, :2], dtype=float)
        self._surface_offset = np.array([0.0, 0.0, config.material.thickness_m / 2.0])
        self._scene = _WorldScene(self)
        self._camera = SimCamera(config.camera, self._scene, seed=config.seed)
        self.truth = GroundTruth(self)

    @property
    def arms(self) -> DualArm:
        """Both arms, as a real cell's :class:`~hardware.interfaces.DualArm`."""
        return self._arms

    @property
    def camera(self) -> RgbdCamera:
        """The top-down camera, as a real cell's :class:`~hardware.interfaces.RgbdCamera`."""
        return self._camera

    @property
    def time(self) -> float:
        """Sim time since the last reset, seconds."""
        return self._physics.time

    @property
    def control_period_s(self) -> float:
        """Length of one :meth:`step`, seconds."""
        return self.config.control_period_s

    def reset(
        self,
        vertices: np.ndarray | None = None,
        *,
        pad_positions: np.ndarray | None = None,
        seed: int | None = None,
        position: tuple[float, float] = (0.0, 0.0),
        neckline_deg: float = 0.0,
    ) -> np.ndarray:
        """Start an episode at time 0: the panel at ``vertices`` or in a random wrinkled state.

        Args:
            vertices: (N, 3) initial panel in Σw, in the template's vertex order; ``None`` makes
                a random wrinkled state (see :mod:`hardware.sim.initial_states`).
            pad_positions: initial pads as in
                :meth:`~hardware.sim.physics.FabricTablePhysics.reset` (``None``: home, hovering).
            seed: seed of the random wrinkled state; ``None`` uses the config's seed.
            position: (x, y) of the random wrinkled state's centroid, metres.
            neckline_deg: neckline orientation of the random wrinkled state, degrees (the method's
                protocol uses 0, 90, 180 and 270).

        Returns:
            (N, 3) the panel the episode starts from.
        """
        if vertices is None:
            vertices = random_wrinkled_state(
                self.template,
                self.config.material,
                seed=self.config.seed if seed is None else seed,
                x=position[0],
                y=position[1],
                neckline_deg=neckline_deg,
                config=self.config.initial_state,
            )
        self._physics.reset(vertices, pad_positions)
        self._revision += 1
        return self._physics.vertices

    @property
    def scene(self) -> SceneSource:
        """What the world's camera watches (for another camera on the same world)."""
        return self._scene

    def step(self, duration_s: float | None = None) -> None:
        """Advance physics and arms by one control period, or by ``duration_s`` (whole ticks)."""
        self._physics.step(self.control_period_s if duration_s is None else duration_s)
        self._revision += 1

    def _meshes(self) -> list[SurfaceMesh]:
        """The moving scene, nearest first: arms, pads, fabric (the table is static)."""
        c = self.config
        meshes: list[SurfaceMesh] = []
        radius, height = c.physics.pad_radius_m, c.physics.pad_height_m
        for pose, base in zip(self._physics.pad_poses(), c.arm_bases, strict=True):
            bottom = pose[:3]
            top = bottom + [0.0, 0.0, height]
            meshes += shapes.arm_links(top, np.asarray(base), c.arm_links)
            meshes.append(shapes.pad(bottom, float(pose[3]), radius, height))
        vertices = self._physics.vertices + self._surface_offset
        meshes.append(shapes.fabric(vertices, self._faces, self._uv))
        return meshes


class _WorldScene:
    """The camera's view of a world (a :class:`~hardware.sim.camera.SceneSource`)."""

    def __init__(self, world: SimWorld) -> None:
        self._world = world

    @property
    def time(self) -> float:
        return self._world.time

    @property
    def revision(self) -> int:
        return self._world._revision

    def meshes(self) -> list[SurfaceMesh]:
        return self._world._meshes()

    def static_meshes(self) -> tuple[SurfaceMesh, ...]:
        return (self._world._table,)


class GroundTruth:
    """Privileged state of a :class:`SimWorld`, which no real robot offers.

    For data generation, oracle perception and evaluation only; a controller that is to run on the
    real cell must not read it.
    """

    def __init__(self, world: SimWorld) -> None:
        self._world = world

    def vertices(self) -> np.ndarray:
        """(N, 3) true panel mesh in Σw (mid-surface), in the template's vertex order."""
        return self._world._physics.vertices

    def faces(self) -> np.ndarray:
        """(F, 3) the panel's faces (the template's)."""
        return self._world.template.faces

    def contact(self) -> tuple[PadContact, PadContact]:
        """Each pad's contact with the fabric (pressing, force, held vertices)."""
        return self._world._physics.contact

    def limits(self) -> tuple[PadLimits, PadLimits]:
        """Which workspace or force limits each pad hit during the last step."""
        return self._world._physics.limits

    def pad_poses(self) -> np.ndarray:
        """(2, 4) true ``(x, y, z, yaw)`` of the left and right pad (z: bottom face)."""
        return self._world._physics.pad_poses()

    def labels(self) -> np.ndarray:
        """(H, W) uint8 label image of the current camera view.

        Values are :data:`~hardware.sim.render.LABEL_TABLE`, ``LABEL_FABRIC``, ``LABEL_ROBOT``
        (pads and arm links) and ``LABEL_NONE`` (no surface); same pixel grid as the frames.
        """
        return self._world._camera.render().labels.copy()

    def fabric_mask(self) -> np.ndarray:
        """(H, W) bool: pixels where the camera sees the fabric."""
        return self._world._camera.render().labels == LABEL_FABRIC

    def depth(self) -> np.ndarray:
        """(H, W) float32 noise-free depth of the current camera view, metres (0: no surface)."""
        return self._world._camera.render().depth.copy()

    @property
    def physics(self) -> FabricTablePhysics:
        """The physics itself, for privileged manipulation (pinning vertices, energy)."""
        return self._world._physics
