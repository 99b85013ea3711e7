"""The simulated fabric table: an XPBD cloth and two pressing pads stepped together.

:class:`FabricTablePhysics` is the one object the simulated world, the simulated arms and the
initial-state generator drive. Its interface (kept stable for :mod:`hardware.sim.world`):

* ``FabricTablePhysics(template, material, config=None, pad_controllers=(left, right), seed=0)``;
  without controllers the pads are parked and take no part (used to generate initial states);
* ``reset(vertices, pad_positions=None)``: set the panel (velocities zero) and the pads;
* ``apply(left, right)``: the :class:`~hardware.interfaces.ArmCommand` each pad follows until the
  next call (their ``profile`` twists sample by sample, one per low-level tick, then the last);
  ``apply_to(side, command)`` commands one pad;
* ``step(duration_s)``: advance by whole low-level ticks (``1 / low_level_rate_hz``; a remainder
  is carried over to the next call);
* ``time``, ``vertices`` (an (N, 3) copy), ``velocities``, ``energy()``;
* ``pad_states() -> (ArmState, ArmState)``: pad pose and the wrench the environment exerts on it
  (``F_z``: contact force, positive while pressing; ``F_x, F_y, τ_z``: the fabric's friction
  reaction on the pad); ``pad_poses() -> (2, 4)`` rows ``(x, y, z, yaw)`` with ``z`` the height
  of the pad's bottom face;
* ``contact -> (PadContact, PadContact)``: which vertices each pad holds (ground truth);
* ``limits -> (PadLimits, PadLimits)``: whether the last ``step`` hit the workspace limits or
  the force limit;
* privileged hooks: ``pin(indices, targets=None)`` makes vertices kinematic and moves them
  linearly to ``targets`` over the next ``step``; ``release(indices=None)`` frees them.

Pads: each pad is a disc of radius ``pad_radius_m`` whose bottom face is its pose ``z``; a rigid
body of mass ``pad_mass_kg`` (yaw inertia ``pad_yaw_inertia_kg_m2``) in ``(x, y, z, yaw)``, pushed
by its :class:`~hardware.interfaces.PadController` at the low-level rate (a
:class:`~hardware.interfaces.PadLawController`'s law runs inside the compiled loop, any other's
``wrench`` is called from Python every tick; gravity is compensated by the arm), by the fabric's
friction reaction and, vertically, by a compliant contact (the pad's rubber face,
``contact_stiffness_n_m``, ``contact_damping_ns_m``) with the table, or with the fabric's top at
``z = thickness`` where fabric lies under it. The contact force is what the wrist
sensor measures and what presses the fabric under the pad onto the table; see
:mod:`hardware.sim.cloth` for how that fabric sticks to or slips under the pad and
:meth:`FabricMaterial.drag_force_threshold` for the resulting slip threshold. A pad in the air
touches fabric only with its bottom face (and its body of height ``pad_height_m`` above it).

Limits: the setpoint is clamped into ``workspace_min``/``workspace_max``, the pad itself is
stopped at them, the controller's wrench is saturated at ``max_force_n``/``max_torque_nm`` and
desired forces above ``max_force_n`` are clipped; each is reported by ``limits``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hardware.interfaces import (
    ARM_SIDES,
    ArmCommand,
    ArmState,
    PadController,
    PadLawController,
    PanelGeometry,
)
from hardware.pad_law import GAINS, check_gains
from hardware.sim.cloth import (
    GRAVITY_M_S2,
    TABLE_CONTACT_TOLERANCE_M,
    ClothModel,
    command_setpoints,
    run_ticks,
)
from hardware.sim.materials import FabricMaterial

# Columns of the pad state: pose (x, y, z, yaw), twist, contact force, reaction (fx, fy, τz).
_S_POSE = slice(0, 4)
_S_TWIST = slice(4, 8)
_S_CONTACT = 8
_S_REACTION = slice(9, 12)
_STATE_COLUMNS = 12
_MAX_PAIRS = 20000


@dataclass(frozen=True)
class PhysicsConfig:
    """Parameters of the fabric-table simulation (SI units).

    Attributes:
        low_level_rate_hz: rate of the pads' low-level control loop, Hz.
        substeps_per_tick: cloth substeps per low-level tick.
        iterations: Gauss–Seidel sweeps per substep.
        strain_limit: stretch ``L / L_0 - 1`` beyond which edges are projected back to it.
        limit_sweeps: strain-limiting sweeps per substep (0 turns strain limiting off).
        compression_ratio: an edge's stiffness while shorter than its rest length, as a fraction
            of its stretch stiffness (see :mod:`hardware.sim.cloth`).
        pad_radius_m: radius of a pad's disc footprint, m.
        pad_height_m: height of a pad's body above its bottom face, m.
        pad_mass_kg: pad (end-effector) mass seen by the controller, kg.
        pad_yaw_inertia_kg_m2: pad yaw inertia, kg m².
        pad_static_friction: pad–fabric static coefficient; ``None`` takes the material's.
        pad_kinetic_friction: pad–fabric kinetic coefficient; ``None`` takes the material's.
        contact_stiffness_n_m: stiffness of a pad's compliant face against the table, N/m.
        contact_damping_ns_m: damping of that contact, N s/m.
        hover_height_m: height of a parked or reset pad's bottom face, m.
        home_positions: (x, y) of the left and right pad after a reset without poses, m.
        workspace_min: lowest (x, y, z) a pad may reach, m.
        workspace_max: highest (x, y, z) a pad may reach, m.
        max_force_n: largest force magnitude applied to a pad, and largest desired force, N.
        max_torque_nm: largest yaw torque applied to a pad, N m.
        collision_radius_m: self-collision distance; ``None`` uses 0.55 mean edge lengths.
        collision_margin_m: extra search radius for the self-collision candidates, m.
        collision_rebuild_substeps: most substeps between rebuilds of the candidates; they are
            rebuilt sooner once a vertex moved half the margin, so no pair can be missed.
        surface_roughness_m: largest per-vertex rest height above the table (seeded; see
            :mod:`hardware.sim.cloth` for why it is needed), m.
        force_noise_std_n: standard deviation of the wrist sensor's force noise, N (seeded).
    """

    low_level_rate_hz: float = 500.0
    substeps_per_tick: int = 2
    iterations: int = 2
    strain_limit: float = 0.0045
    limit_sweeps: int = 4
    compression_ratio: float = 0.005
    pad_radius_m: float = 0.025
    pad_height_m: float = 0.03
    pad_mass_kg: float = 1.0
    pad_yaw_inertia_kg_m2: float = 0.01
    pad_static_friction: float | None = None
    pad_kinetic_friction: float | None = None
    contact_stiffness_n_m: float = 5000.0
    contact_damping_ns_m: float = 20.0
    hover_height_m: float = 0.05
    home_positions: tuple[tuple[float, float], tuple[float, float]] = ((-0.2, 0.0), (0.2, 0.0))
    workspace_min: tuple[float, float, float] = (-0.6, -0.45, -0.01)
    workspace_max: tuple[float, float, float] = (0.6, 0.45, 0.3)
    max_force_n: float = 20.0
    max_torque_nm: float = 2.0
    collision_radius_m: float | None = None
    collision_margin_m: float = 0.006
    collision_rebuild_substeps: int = 100
    surface_roughness_m: float = 3e-4
    force_noise_std_n: float = 0.0

    def __post_init__(self) -> None:
        positive = (
            "low_level_rate_hz",
            "pad_radius_m",
            "pad_height_m",
            "pad_mass_kg",
            "pad_yaw_inertia_kg_m2",
            "contact_stiffness_n_m",
            "hover_height_m",
            "max_force_n",
            "max_torque_nm",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.strain_limit < 1:
            raise ValueError(f"strain_limit must lie in (0, 1), got {self.strain_limit}")
        if not 0 < self.compression_ratio <= 1:
            raise ValueError(f"compression_ratio must lie in (0, 1], got {self.compression_ratio}")
        if not (isinstance(self.limit_sweeps, int) and self.limit_sweeps >= 0):
            raise ValueError(f"limit_sweeps must be an integer >= 0, got {self.limit_sweeps!r}")
        for name in ("substeps_per_tick", "iterations", "collision_rebuild_substeps"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        for name in (
            "contact_damping_ns_m",
            "collision_margin_m",
            "surface_roughness_m",
            "force_noise_std_n",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("pad_static_friction", "pad_kinetic_friction"):
            if getattr(self, name) is not None and not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0 or None, got {getattr(self, name)}")
        if self.collision_radius_m is not None and not self.collision_radius_m > 0:
            raise ValueError(
                f"collision_radius_m must be > 0 or None, got {self.collision_radius_m}"
            )
        low, high = np.asarray(self.workspace_min, float), np.asarray(self.workspace_max, float)
        if low.shape != (3,) or high.shape != (3,) or not np.all(low < high):
            raise ValueError(
                f"workspace_min must be below workspace_max in x, y and z, got {low} and {high}"
            )
        if not low[2] <= self.hover_height_m <= high[2]:
            raise ValueError(
                f"hover_height_m {self.hover_height_m} must lie within the workspace z range "
                f"[{low[2]}, {high[2]}]"
            )
        homes = np.asarray(self.home_positions, float)
        if homes.shape != (2, 2) or not (np.all(homes >= low[:2]) and np.all(homes <= high[:2])):
            raise ValueError(f"home_positions must be two (x, y) inside the workspace, got {homes}")

    @property
    def tick_s(self) -> float:
        """Length of one low-level tick, s."""
        return 1.0 / self.low_level_rate_hz

    @property
    def substep_s(self) -> float:
        """Length of one cloth substep, s."""
        return self.tick_s / self.substeps_per_tick


@dataclass(frozen=True)
class PadContact:
    """Ground truth of one pad's contact with the fabric.

    Attributes:
        pressing: whether the pad presses on the table or the fabric.
        force_n: contact force, N.
        held_vertices: indices of the vertices pressed between the pad and the table.
    """

    pressing: bool
    force_n: float
    held_vertices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))


@dataclass(frozen=True)
class PadLimits:
    """Which limits one pad hit during the last ``step``.

    Attributes:
        workspace: the setpoint or the pad was clamped to the workspace.
        force: the controller's wrench or the desired force was saturated at the maximum.
    """

    workspace: bool = False
    force: bool = False


class FabricTablePhysics:
    """The cloth on the table and two pads, on a simulation clock.

    Args:
        template: the panel's template mesh; the cloth starts flat on it.
        material: fabric parameters.
        config: simulation parameters.
        pad_controllers: the low-level laws of the left and right pad, or ``None`` to park the
            pads out of the simulation.
        seed: seed of the surface roughness and the sensor noise.
    """

    def __init__(
        self,
        template: PanelGeometry,
        material: FabricMaterial,
        config: PhysicsConfig | None = None,
        pad_controllers: tuple[PadController, PadController] | None = None,
        seed: int = 0,
    ) -> None:
        self.config = config or PhysicsConfig()
        self.material = material
        self.template = template
        if pad_controllers is not None and (
            len(pad_controllers) != 2
            or not all(isinstance(c, PadController) for c in pad_controllers)
        ):
            raise ValueError("pad_controllers must be a (left, right) pair of PadControllers")
        self.pad_controllers = pad_controllers
        # laws the kernel can run itself, instead of a Python call per pad and tick
        self._law_gains = None
        if pad_controllers is not None and all(
            isinstance(c, PadLawController) for c in pad_controllers
        ):
            self._law_gains = np.stack([check_gains(c.pad_law_gains()) for c in pad_controllers])
        self.model = ClothModel.build(template, material, self.config.collision_radius_m)
        c = self.config
        self._mu_ps = (
            material.pad_static_friction if c.pad_static_friction is None else c.pad_static_friction
        )
        self._mu_pk = (
            material.pad_kinetic_friction
            if c.pad_kinetic_friction is None
            else c.pad_kinetic_friction
        )
        if self._mu_pk > self._mu_ps:
            raise ValueError(f"pad kinetic friction {self._mu_pk} exceeds static {self._mu_ps}")
        self._inv_mass = 1.0 / self.model.mass
        self._rng = np.random.default_rng(seed)
        n = self.model.n_vertices
        self._floor = self._rng.uniform(0.0, self.config.surface_roughness_m, n)
        self._x = np.zeros((n, 3))
        self._x_prev = np.zeros((n, 3))
        self._v = np.zeros((n, 3))
        self._pinned = np.zeros(n, dtype=np.bool_)
        self._stuck = np.full(n, -1, dtype=np.int64)
        self._grip = np.zeros(2, dtype=np.bool_)
        self._limit_lam = np.zeros(len(self.model.edges))
        self._pin_from = np.zeros((n, 3))
        self._pin_to = np.zeros((n, 3))
        self._pairs = np.zeros((_MAX_PAIRS, 2), dtype=np.int64)
        self._pair_distance = np.zeros(_MAX_PAIRS)
        self._counters = np.zeros(2, dtype=np.int64)  # [n_pairs, substeps since rebuild]
        self._rebuilt_at = np.zeros((n, 3))  # positions at the last rebuild of the pairs
        self._pads = np.zeros((2, _STATE_COLUMNS))
        self._setpoints = np.zeros((2, 3))
        self._commands = [ArmCommand(), ArmCommand()]
        self._profile_index = np.zeros(2, dtype=np.int64)
        self._limit_flags = np.zeros((2, 2), dtype=np.bool_)
        self._time = 0.0
        self._carry_s = 0.0
        self._kernel_args: tuple[tuple, tuple] | None = None
        self._workspace = tuple(
            np.asarray(bound, dtype=np.float64)
            for bound in (self.config.workspace_min, self.config.workspace_max)
        )
        self._no_law = (
            False,
            np.zeros((2, GAINS)),
            np.zeros((1, 3)),
            np.zeros((2, 2), dtype=np.int64),
            np.zeros(2, dtype=np.int64),
            np.zeros((2, 3)),
            np.zeros(2),
            np.zeros((1, 2)),
        )
        self.reset(template.vertices)

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Simulation time, s."""
        return self._time

    @property
    def vertices(self) -> np.ndarray:
        """(N, 3) copy of the cloth's vertex positions in Σw, m."""
        return self._x.copy()

    @property
    def velocities(self) -> np.ndarray:
        """(N, 3) copy of the vertex velocities, m/s."""
        return self._v.copy()

    @property
    def has_pads(self) -> bool:
        """Whether the pads take part (controllers were given)."""
        return self.pad_controllers is not None

    @property
    def panel_weight_n(self) -> float:
        """Weight of the panel, N."""
        return self.model.total_mass * GRAVITY_M_S2

    def energy(self) -> float:
        """Mechanical energy of the cloth (kinetic, gravity, stretch, bending), J."""
        return self.model.energy(self._x, self._v, self.config.compression_ratio)

    def reset(self, vertices: np.ndarray, pad_positions: np.ndarray | None = None) -> None:
        """Place the cloth at rest at ``vertices`` and the pads at ``pad_positions``.

        Args:
            vertices: (N, 3) positions in the template's vertex order; none below the table.
            pad_positions: (2, 2) xy (at hover height, yaw 0), (2, 3) xyz or (2, 4) poses
                ``(x, y, z, yaw)``; ``None`` puts them at ``home_positions`` at hover height.

        Raises:
            ValueError: on wrong shapes, non-finite values or vertices below the table.
        """
        x = np.array(vertices, dtype=np.float64)
        if x.shape != self._x.shape or not np.all(np.isfinite(x)):
            raise ValueError(f"vertices must be finite with shape {self._x.shape}, got {x.shape}")
        if x[:, 2].min() < -TABLE_CONTACT_TOLERANCE_M:
            raise ValueError(f"vertices must not lie below the table, lowest z = {x[:, 2].min()}")
        x[:, 2] = np.maximum(x[:, 2], self._floor)
        self._x[:] = x
        self._x_prev[:] = x
        self._v[:] = 0.0
        self._pinned[:] = False
        self._stuck[:] = -1
        self._grip[:] = False
        self._limit_lam[:] = 0.0
        poses = self._pad_poses_from(pad_positions)
        self._pads[:] = 0.0
        self._pads[:, _S_POSE] = poses
        self._setpoints[:] = poses[:, [0, 1, 3]]
        self._commands = [ArmCommand(), ArmCommand()]
        self._profile_index[:] = 0
        self._limit_flags[:] = False
        self._counters[:] = (0, self.config.collision_rebuild_substeps)
        self._time = 0.0
        self._carry_s = 0.0

    def _pad_poses_from(self, pad_positions: np.ndarray | None) -> np.ndarray:
        c = self.config
        poses = np.zeros((2, 4))
        poses[:, 2] = c.hover_height_m
        if pad_positions is None:
            poses[:, :2] = c.home_positions
            return poses
        given = np.asarray(pad_positions, dtype=float)
        if given.ndim != 2 or given.shape[0] != 2 or given.shape[1] not in (2, 3, 4):
            raise ValueError(f"pad_positions must be (2, 2), (2, 3) or (2, 4), got {given.shape}")
        if not np.all(np.isfinite(given)):
            raise ValueError("pad_positions must be finite")
        poses[:, : given.shape[1]] = given
        low, high = np.asarray(c.workspace_min), np.asarray(c.workspace_max)
        if np.any(poses[:, :3] < low) or np.any(poses[:, :3] > high):
            raise ValueError(
                f"pad_positions {poses[:, :3]} must lie inside the workspace {low}..{high}"
            )
        return poses

    # ------------------------------------------------------------------ pads
    def apply(self, left: ArmCommand, right: ArmCommand) -> None:
        """Command both pads until the next call.

        Raises:
            RuntimeError: the physics was built without pad controllers.
        """
        self.apply_to("left", left)
        self.apply_to("right", right)

    def apply_to(self, side: str, command: ArmCommand) -> None:
        """Command one pad (``"left"`` or ``"right"``) until its next command.

        Raises:
            RuntimeError: the physics was built without pad controllers.
            ValueError: an unknown side.
            TypeError: ``command`` is not an :class:`ArmCommand`.
        """
        p = side_index(side)
        if not self.has_pads:
            raise RuntimeError(
                "this FabricTablePhysics has no pad controllers; pass pad_controllers"
            )
        if not isinstance(command, ArmCommand):
            raise TypeError(f"command must be an ArmCommand, got {type(command).__name__}")
        self._commands[p] = command
        self._profile_index[p] = 0

    def pad_poses(self) -> np.ndarray:
        """(2, 4) rows ``(x, y, z, yaw)`` of the left and right pad (z: bottom face), m and rad."""
        return self._pads[:, _S_POSE].copy()

    def pad_states(self) -> tuple[ArmState, ArmState]:
        """The left and right pad's pose and the wrench the environment exerts on it."""
        return tuple(self._pad_state(p) for p in range(2))

    def _pad_state(self, p: int) -> ArmState:
        row = self._pads[p]
        force = np.array([row[9], row[10], row[_S_CONTACT]])
        if self.config.force_noise_std_n > 0:
            force = force + self._rng.normal(0.0, self.config.force_noise_std_n, 3)
        return ArmState(
            position=row[0:3].copy(),
            orientation=np.array([0.0, 0.0, row[3]]),
            force=force,
            torque=np.array([0.0, 0.0, row[11]]),
            timestamp=self._time,
        )

    @property
    def contact(self) -> tuple[PadContact, PadContact]:
        """Ground truth of each pad's contact with the fabric."""
        result = []
        r2 = self.config.pad_radius_m**2
        for p in range(2):
            row = self._pads[p]
            force = float(row[_S_CONTACT])
            pressing = self.has_pads and force > 0.0
            held = np.zeros(0, dtype=int)
            if pressing:
                near = np.sum((self._x[:, :2] - row[:2]) ** 2, axis=1) <= r2
                on_table = self._x[:, 2] <= self._floor + TABLE_CONTACT_TOLERANCE_M
                held = np.flatnonzero(near & on_table & ~self._pinned)
            result.append(PadContact(pressing, force, held))
        return tuple(result)

    @property
    def limits(self) -> tuple[PadLimits, PadLimits]:
        """Which limits each pad hit during the last :meth:`step`."""
        return tuple(PadLimits(bool(f[0]), bool(f[1])) for f in self._limit_flags)

    # ------------------------------------------------------------------ privileged hooks
    @property
    def pinned(self) -> np.ndarray:
        """Indices of the kinematically pinned vertices."""
        return np.flatnonzero(self._pinned)

    def pin(self, indices: np.ndarray, targets: np.ndarray | None = None) -> None:
        """Pin vertices and move them linearly to ``targets`` during the next :meth:`step`.

        A pinned vertex is kinematic: it pulls its neighbours but feels no force. Pinning again
        sets new targets from where the vertices are.

        Args:
            indices: vertex indices.
            targets: (len(indices), 3) positions at the end of the next step; ``None`` holds them.
        """
        idx = np.asarray(indices, dtype=int).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.model.n_vertices):
            raise ValueError(f"vertex indices must lie in [0, {self.model.n_vertices}), got {idx}")
        goal = self._x[idx] if targets is None else np.asarray(targets, dtype=float).reshape(-1, 3)
        if goal.shape != (idx.size, 3) or not np.all(np.isfinite(goal)):
            raise ValueError(f"targets must be finite with shape {(idx.size, 3)}, got {goal.shape}")
        if goal.size and goal[:, 2].min() < 0:
            raise ValueError("pin targets must not lie below the table")
        self._pinned[idx] = True
        self._pin_from[idx] = self._x[idx]
        self._pin_to[idx] = goal

    def release(self, indices: np.ndarray | None = None) -> None:
        """Release pinned vertices (all when ``indices`` is ``None``); they keep their velocity."""
        if indices is None:
            self._pinned[:] = False
        else:
            self._pinned[np.asarray(indices, dtype=int)] = False

    # ------------------------------------------------------------------ stepping
    def step(self, duration_s: float) -> None:
        """Advance by ``duration_s`` in whole low-level ticks (a remainder carries over).

        Raises:
            ValueError: on a negative duration.
        """
        if not duration_s >= 0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s}")
        tick = self.config.tick_s
        total = duration_s + self._carry_s
        n_ticks = int(math.floor(total / tick + 1e-9))
        self._carry_s = max(0.0, total - n_ticks * tick)
        self._limit_flags[:] = False
        if n_ticks == 0:
            return
        self._pin_from[self._pinned] = self._x[self._pinned]
        if not self.has_pads:
            self._run(n_ticks, 0, n_ticks, np.zeros((2, 4)), active=False)
        elif self._law_gains is not None:
            law = (True, self._law_gains, *self._command_args(n_ticks))
            self._run(n_ticks, 0, n_ticks, np.zeros((2, 4)), active=True, law=law)
        else:
            commands = self._command_args(n_ticks)
            for k in range(n_ticks):
                self._run(1, k, n_ticks, self._wrenches(k, commands), active=True)
        self._pin_from[self._pinned] = self._pin_to[self._pinned]
        self._time += n_ticks * tick

    def _wrenches(self, k: int, commands: tuple) -> np.ndarray:
        """Tick ``k``'s wrenches of the pad controllers, called from Python."""
        c = self.config
        setpoint_pose, setpoint_twist, forces = np.zeros((2, 4)), np.zeros((2, 4)), np.zeros((2, 2))
        command_setpoints(
            k,
            c.tick_s,
            *commands,
            c.hover_height_m,
            self._pads,
            *self._workspace,
            c.max_force_n,
            self._limit_flags,
            setpoint_pose,
            setpoint_twist,
            forces,
        )
        wrenches = np.zeros((2, 4))
        for p in range(2):
            row = self._pads[p]
            wrenches[p] = self.pad_controllers[p].wrench(
                row[_S_POSE].copy(),
                row[_S_TWIST].copy(),
                setpoint_pose[p],
                setpoint_twist[p],
                float(forces[p, 1]),
                float(forces[p, 0]),
            )
        return wrenches

    def _command_args(self, n_ticks: int) -> tuple:
        """The commands of the next ``n_ticks`` as :func:`command_setpoints` takes them.

        ``(profiles, profile_range, profile_index, setpoints, desired, noise)``: each pad's twist
        samples (a command without a profile holds its one twist), the force noise of every tick
        (drawn pad by pad, tick by tick), and the setpoint state, updated in place.
        """
        c = self.config
        rows, ranges = [], np.zeros((2, 2), dtype=np.int64)
        for p, command in enumerate(self._commands):
            if command.profile is not None and len(command.profile):
                twists = np.asarray(command.profile, dtype=np.float64)[:, :3]
            else:
                twists = np.array([[command.vx, command.vy, command.wz]], dtype=np.float64)
            ranges[p] = (sum(len(r) for r in rows), len(twists))
            rows.append(twists)
        if c.force_noise_std_n > 0:
            noise = self._rng.normal(0.0, c.force_noise_std_n, (n_ticks, 2))
        else:
            noise = np.zeros((n_ticks, 2))
        desired = np.array([float(command.fz) for command in self._commands])
        profiles = np.ascontiguousarray(np.concatenate(rows))
        return profiles, ranges, self._profile_index, self._setpoints, desired, noise

    def _run(
        self,
        n_ticks: int,
        first_tick: int,
        total_ticks: int,
        wrenches: np.ndarray,
        active: bool,
        law: tuple | None = None,
    ):
        if self._kernel_args is None:
            self._kernel_args = self._static_kernel_args()
        before, after = self._kernel_args
        per = self.config.substeps_per_tick
        run_ticks(
            n_ticks,
            first_tick * per,
            total_ticks * per,
            *before,
            wrenches,
            active,
            *(law or self._no_law),
            self.config.hover_height_m,
            *after,
        )

    def _static_kernel_args(self) -> tuple[tuple, tuple]:
        """The arguments of :func:`run_ticks` around ``(wrenches, active)``, built once.

        The arrays among them are updated in place, never replaced, so the tuples stay valid.
        """
        c = self.config
        m = self.model
        mat = self.material
        stretch_alpha = m.edge_compliance / c.substep_s**2
        before = (
            c.substeps_per_tick,
            c.tick_s,
            c.iterations,
            m.rest_lengths * (1.0 + c.strain_limit),  # the strain limit per edge
            c.limit_sweeps,
            self._x,
            self._x_prev,
            self._v,
            self._floor,
            m.mass,
            self._inv_mass,
            m.edges,
            m.rest_lengths,
            np.column_stack((stretch_alpha, stretch_alpha / c.compression_ratio)),
            m.bend_stencils,
            m.bend_weights,
            m.bend_compliance,
            m.rest_positions,
            self._pairs,
            self._pair_distance,
            self._counters,
            self._rebuilt_at,
            m.collision_radius,
            m.collision_radius + c.collision_margin_m,
            c.collision_rebuild_substeps,
            self._pinned,
            self._stuck,
            self._grip,
            self._limit_lam,
            self._pin_from,
            self._pin_to,
            self._pads,
        )
        after = (
            self._limit_flags,
            *self._workspace,
            c.max_force_n,
            c.max_torque_nm,
            c.pad_mass_kg,
            c.pad_yaw_inertia_kg_m2,
            c.pad_radius_m,
            c.pad_height_m,
            c.contact_stiffness_n_m,
            c.contact_damping_ns_m,
            GRAVITY_M_S2,
            mat.damping_per_s,
            mat.thickness_m,
            mat.table_static_friction,
            mat.table_kinetic_friction,
            self._mu_ps,
            self._mu_pk,
        )
        return before, after


def side_index(side: str) -> int:
    """0 for ``"left"``, 1 for ``"right"``."""
    if side not in ARM_SIDES:
        raise ValueError(f"arm side must be one of {ARM_SIDES}, got {side!r}")
    return ARM_SIDES.index(side)
