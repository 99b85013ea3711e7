"""A MuJoCo fabric table: the second backend of the simulator-fidelity cross-check (issue 23).

:class:`MujocoFabricTable` satisfies :class:`hardware.sim.scenarios.FabricTable`, so the fidelity
scenarios run unchanged on rtff's :class:`~hardware.sim.physics.FabricTablePhysics` and on MuJoCo
(tested with mujoco 4.1.0; ``pip install mujoco``). It builds, from rtff's own parameters:

* the cloth: ``<flexcomp type="direct" dim="2">`` on the template's vertices and faces (same
  vertex order), with rtff's lumped vertex masses (areal density times a third of each adjacent
  triangle, set per vertex body) and StVK shell elasticity (``elastic2d="both"``). MuJoCo derives
  the bending rigidity from the same ``E`` and ``t`` as the membrane stiffness, so the model uses
  the effective pair of :func:`effective_thickness`: ``E' t' = E t`` (same stretch) and
  ``E' t'³ / (12 (1 - ν²)) = bending_stiffness_nm`` (same bending; for the default fabric
  ``t' = 0.14 t``). The velocity damping ``damping_per_s`` becomes a dof damping ``m_i c`` on
  each vertex. The collision radius is half the real thickness; the sheet's mid-surface rests at
  that height and :attr:`MujocoFabricTable.vertices` lowers it again, so a flat panel reads as
  the template (z = 0) as rtff's does;
* the table: a plane, friction ``table_kinetic_friction``;
* the pads: bodies of ``pad_mass_kg`` (yaw inertia ``pad_yaw_inertia_kg_m2``) on slide joints
  x, y, z and a yaw hinge, gravity compensated (``gravcomp``), a cylinder of ``pad_radius_m`` and
  ``pad_height_m`` whose bottom face is the pose's z, friction ``pad_static_friction``. At the
  low-level rate each pad's :class:`~hardware.interfaces.PadController` gets exactly what
  ``FabricTablePhysics._wrenches`` gives it (setpoint integrated from the command's twist or
  profile, clamped to the workspace, desired force clipped at ``max_force_n``, the measured
  ``F_z`` of the previous tick) and its wrench is held in ``qfrc_applied`` for the tick;
* the sensed wrench: the sum of :func:`mujoco.mj_contactForce` over the contacts of a pad's
  geoms, in Σw: ``F_z`` the contact force, ``F_x, F_y`` the friction reaction.

Options (:class:`MujocoOptions`), chosen by measurement on the default template and fabric (the
4 N drag scenario, 2.2 s simulated; rtff gives follow 1.00 and drag force 1.74 N):

* ``integrator="discrete"`` (Newton solver): MuJoCo 4.1 rejects ``<elasticity>`` under
  ``implicit``/``implicitfast``; discrete integrates the stiff shell implicitly, stable at one
  2 ms step per tick (``substeps_per_tick=1``; two substeps were ~1.4x slower and changed
  nothing measured);
* soft contacts with ``solref = (2 ms, 1)``, ``solimp = (0.9999, 0.9999, 1 mm)``: the default
  ``solref``/``solimp`` scale the contact stiffness by the tiny vertex masses, and the 1 kg pad
  sinks through the sheet onto the table;
* elliptic cone; ``impratio=10`` gave follow 0.38 / drag 1.81 N against 0.31 / 1.76 N with 1 at
  ~1.6x the wall time, so it stays 1;
* a cylinder pad face (``pad_spheres=False``): a face tiled by 19 spheres of 4 mm gave follow
  0.38–0.41 but drag 1.42–2.06 N;
* no IPC: ``<flag ipc="enable"/>`` (4.1 now gives IPC lagged Coulomb friction) with the sphere
  face gave follow 0.51 but a drag force of 0.50 N (the pad's load hardly reaches the table's
  friction), and with the cylinder face the sheet blew up (follow 2.7, 18 % strain);
* no cloth self-collision (rtff has it): it costs time and the scenarios fold the panel once.

Caveats (what does not match rtff, and why):

* MuJoCo's pad grip creeps: with every combination above the fabric under a 4 N pad follows
  only 0.3–0.5 of its travel while the table's kinetic friction on the panel (≈ ``μ_t,k (F_z +
  W)``) is reproduced. The soft contact's friction rows act on the light vertices, whose
  regularisation lets them slip under a tangential load far below ``μ F_z``; rtff's sandwich
  friction holds them exactly. The follow ratios are MuJoCo's contact model, not the fabric's;
* MuJoCo's Coulomb friction has one coefficient per pair: the table takes the kinetic and the pad
  the static coefficient (the regime of a drag: the panel slides on the table, the pad grips),
  so rtff's static breakaway of the panel from rest is absent;
* the pad contact is rigid, rtff's is a compliant face (``contact_stiffness_n_m``). The z force
  loop (feed-forward plus ``k_f = 1`` feedback of the previous tick's force) then rings at a few
  ticks' period by about ±10 % around ``F_z^d`` at 4 N (its mean is ``F_z^d``); at 1 N and
  below the pad chatters on the sheet: the sampled planar force is 0 N at 1 N and 0.66–0.73 N,
  above ``μ_p F_z``, at 0.3 and 0.2 N, so low-force drags are not comparable with rtff. A
  compliant face (a child body on a sprung z slide, ``contact_stiffness_n_m``) was tried and
  dropped: under the discrete integrator it settled at the wrong force;
* the compression ridge (32 mm while pressed) fell flat after the lift (0.0 mm; rtff keeps it),
  and vertices sank 1.5 mm into the table under the pads: the pads dragged across the sheet
  rather than carrying it, and without self-collision the fold can pass through itself;
* about 0.05x real time on one core (rtff: see `bench_sim`), so the cross-check is a benchmark,
  not a test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from hardware.interfaces import ArmCommand, ArmState, PadController, PanelGeometry
from hardware.sim.materials import FabricMaterial
from hardware.sim.physics import PhysicsConfig

_CLOTH = "cloth"
_PADS = ("left_pad", "right_pad")


@dataclass(frozen=True)
class MujocoOptions:
    """Choices of the MuJoCo model that rtff's parameters do not fix (see the module docstring).

    Attributes:
        substeps_per_tick: MuJoCo steps per low-level tick.
        ipc: use the experimental IPC flex contact.
        contact_solref: time constant and damping ratio of every contact.
        contact_solimp: impedance of every contact.
        self_collide: whether the cloth collides with itself.
        cone: friction cone, ``"elliptic"`` or ``"pyramidal"``.
        impratio: ratio of frictional to normal constraint impedance.
        pad_spheres: tile each pad's bottom face with spheres instead of a flat cylinder.
        face_sphere_radius_m: radius of those spheres, m.
    """

    substeps_per_tick: int = 1
    ipc: bool = False
    contact_solref: tuple[float, float] = (0.002, 1.0)
    contact_solimp: tuple[float, float, float] = (0.9999, 0.9999, 0.001)
    self_collide: bool = False
    cone: str = "elliptic"
    impratio: float = 1.0
    pad_spheres: bool = False
    face_sphere_radius_m: float = 0.004


def effective_thickness(material: FabricMaterial) -> tuple[float, float]:
    """Young's modulus and thickness ``(E', t')`` with ``E' t' = E t`` and the material's bending.

    MuJoCo derives a shell's bending rigidity ``E' t'^3 / (12 (1 - ν²))`` from the same modulus
    and thickness as its membrane stiffness ``E' t'``; holding the product keeps the stretch.
    """
    membrane = material.youngs_modulus_pa * material.thickness_m
    nu = material.poisson_ratio
    thickness = math.sqrt(12.0 * (1.0 - nu**2) * material.bending_stiffness_nm / membrane)
    return membrane / thickness, thickness


def lumped_masses(template: PanelGeometry, areal_density: float) -> np.ndarray:
    """Vertex masses: areal density times a third of each adjacent triangle (as rtff's cloth)."""
    x = np.asarray(template.vertices, dtype=float)
    faces = np.asarray(template.faces)
    areas = 0.5 * np.linalg.norm(
        np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]]), axis=1
    )
    masses = np.zeros(len(x))
    np.add.at(masses, faces.ravel(), np.repeat(areal_density * areas / 3.0, 3))
    return masses


def _face_tiles(pad_radius: float, sphere_radius: float) -> np.ndarray:
    """(K, 2) centres of spheres on a hexagonal lattice tiling a pad's disc."""
    spacing = 2.0 * sphere_radius
    reach = pad_radius - sphere_radius
    n = int(reach // spacing) + 1
    centres = [
        ((i + 0.5 * (j % 2)) * spacing, j * spacing * math.sqrt(3.0) / 2.0)
        for j in range(-2 * n, 2 * n + 1)
        for i in range(-n - 1, n + 2)
    ]
    points = np.array(centres)
    return points[np.hypot(points[:, 0], points[:, 1]) <= reach + 1e-12]


def _model_xml(
    template: PanelGeometry,
    material: FabricMaterial,
    config: PhysicsConfig,
    options: MujocoOptions,
) -> str:
    """The MJCF of the table, the cloth (mass set afterwards, per vertex) and the two pads."""
    young, thickness = effective_thickness(material)
    radius = 0.5 * material.thickness_m
    points = np.asarray(template.vertices, dtype=float).copy()
    points[:, 2] += radius
    point_attr = " ".join(f"{v:.9g}" for v in points.ravel())
    element_attr = " ".join(str(int(i)) for i in np.asarray(template.faces).ravel())
    solref = " ".join(f"{v:g}" for v in options.contact_solref)
    solimp = " ".join(f"{v:g}" for v in options.contact_solimp)
    half_height = 0.5 * config.pad_height_m
    contact = (
        f'friction="{material.pad_static_friction} 0 0" solref="{solref}" solimp="{solimp}"'
        ' condim="3"'
    )
    if options.pad_spheres:
        face = options.face_sphere_radius_m
        face_geoms = "\n".join(
            f'<geom type="sphere" size="{face}" pos="{x:.6g} {y:.6g} {face}" {contact}/>'
            for x, y in _face_tiles(config.pad_radius_m, face)
        )
        body_half = 0.5 * (config.pad_height_m - 2.0 * face)
        face_geoms += (
            f'\n<geom type="cylinder" size="{config.pad_radius_m} {body_half}"'
            f' pos="0 0 {2.0 * face + body_half}" {contact}/>'
        )
    else:
        face_geoms = (
            f'<geom type="cylinder" size="{config.pad_radius_m} {half_height}"'
            f' pos="0 0 {half_height}" {contact}/>'
        )
    timestep = config.tick_s / options.substeps_per_tick
    ipc = '<flag ipc="enable"/>' if options.ipc else ""
    selfcollide = "auto" if options.self_collide else "none"
    pads = "\n".join(
        f"""
    <body name="{name}" gravcomp="1">
      <inertial pos="0 0 {half_height}" mass="{config.pad_mass_kg}"
                diaginertia="{config.pad_yaw_inertia_kg_m2} {config.pad_yaw_inertia_kg_m2}
                             {config.pad_yaw_inertia_kg_m2}"/>
      <joint name="{name}_x" type="slide" axis="1 0 0"/>
      <joint name="{name}_y" type="slide" axis="0 1 0"/>
      <joint name="{name}_z" type="slide" axis="0 0 1"/>
      <joint name="{name}_yaw" type="hinge" axis="0 0 1"/>
      {face_geoms}
    </body>"""
        for name in _PADS
    )
    return f"""
<mujoco model="rtff_fabric_table">
  <option timestep="{timestep}" integrator="discrete" solver="Newton" cone="{options.cone}"
          impratio="{options.impratio}" tolerance="1e-8" iterations="100">
    {ipc}
  </option>
  <worldbody>
    <geom name="table" type="plane" size="2 2 0.1"
          friction="{material.table_kinetic_friction} 0 0" solref="{solref}" solimp="{solimp}"
          condim="3"/>
    <flexcomp name="{_CLOTH}" type="direct" dim="2" radius="{radius}" mass="1"
              point="{point_attr}" element="{element_attr}">
      <elasticity young="{young}" poisson="{material.poisson_ratio}" thickness="{thickness}"
                  elastic2d="both"/>
      <contact selfcollide="{selfcollide}" condim="3" friction="0 0 0" solref="{solref}"
               solimp="{solimp}"/>
    </flexcomp>
    {pads}
  </worldbody>
</mujoco>
"""


class MujocoFabricTable:
    """rtff's fabric table (template cloth, two pressing pads) built in MuJoCo.

    Args:
        template: the panel's mesh (its vertices and faces become the flex).
        material: the fabric.
        pad_controllers: the left and right pad's low-level law.
        config: rtff's physics parameters (pads, low-level rate, workspace, limits).
        options: the MuJoCo-specific choices.
    """

    def __init__(
        self,
        template: PanelGeometry,
        material: FabricMaterial,
        pad_controllers: tuple[PadController, PadController],
        config: PhysicsConfig | None = None,
        options: MujocoOptions | None = None,
    ) -> None:
        self.template = template
        self.material = material
        self.pad_controllers = pad_controllers
        self.config = config or PhysicsConfig()
        self.options = options or MujocoOptions()
        spec = mujoco.MjSpec.from_string(_model_xml(template, material, self.config, self.options))
        masses = lumped_masses(template, material.areal_density_kg_m2)
        for i, mass in enumerate(masses):
            spec.body(f"{_CLOTH}_{i}").mass = mass
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        bodies = self.model.flex_vertbodyid[: self.model.nflexvert]
        self._vertex_qpos = np.array(
            [self.model.jnt_qposadr[self.model.body_jntadr[b]] for b in bodies]
        )[:, None] + np.arange(3)
        self._vertex_dof = np.array(
            [self.model.jnt_dofadr[self.model.body_jntadr[b]] for b in bodies]
        )[:, None] + np.arange(3)
        self.model.dof_damping[self._vertex_dof] = material.damping_per_s * masses[:, None]
        self._pad_qpos = np.array(
            [
                [self.model.joint(f"{n}_{a}").qposadr[0] for a in ("x", "y", "z", "yaw")]
                for n in _PADS
            ]
        )
        self._pad_dof = np.array(
            [
                [self.model.joint(f"{n}_{a}").dofadr[0] for a in ("x", "y", "z", "yaw")]
                for n in _PADS
            ]
        )
        self._pad_body = np.array([self.model.body(n).id for n in _PADS])
        self._setpoints = np.zeros((2, 3))
        self._commands = [ArmCommand(), ArmCommand()]
        self._profile_index = [0, 0]
        self._forces = np.zeros((2, 3))
        self._carry_s = 0.0
        self.reset(template.vertices)

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    @property
    def vertices(self) -> np.ndarray:
        """(N, 3) vertex positions (mid-surface, lowered by the fabric's half thickness), m."""
        x = self.data.qpos[self._vertex_qpos] + self.template.vertices
        return np.asarray(x, dtype=float)

    def reset(self, vertices: np.ndarray, pad_positions: np.ndarray | None = None) -> None:
        """Place the panel at rest at ``vertices`` and the pads at ``pad_positions``.

        Args:
            vertices: (N, 3) positions in the template's vertex order.
            pad_positions: (2, 2) xy (at hover height), (2, 3) xyz or (2, 4) poses
                ``(x, y, z, yaw)``; ``None`` puts them at ``home_positions`` at hover height.
        """
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._vertex_qpos] = np.asarray(vertices, float) - self.template.vertices
        poses = np.zeros((2, 4))
        poses[:, 2] = self.config.hover_height_m
        if pad_positions is None:
            poses[:, :2] = self.config.home_positions
        else:
            given = np.asarray(pad_positions, dtype=float)
            poses[:, : given.shape[1]] = given
        self.data.qpos[self._pad_qpos] = poses
        self._setpoints[:] = poses[:, [0, 1, 3]]
        self._commands = [ArmCommand(), ArmCommand()]
        self._profile_index = [0, 0]
        self._forces[:] = 0.0
        self._carry_s = 0.0
        mujoco.mj_forward(self.model, self.data)

    def apply(self, left: ArmCommand, right: ArmCommand) -> None:
        """Command both pads until the next call."""
        self._commands = [left, right]
        self._profile_index = [0, 0]

    def pad_poses(self) -> np.ndarray:
        """(2, 4) rows ``(x, y, z, yaw)`` of the pads (z: bottom face), m and rad."""
        return self.data.qpos[self._pad_qpos].copy()

    def pad_states(self) -> tuple[ArmState, ArmState]:
        """Pose and the force the environment exerts on each pad."""
        poses = self.pad_poses()
        return tuple(
            ArmState(
                position=poses[p, :3],
                orientation=np.array([0.0, 0.0, poses[p, 3]]),
                force=self._forces[p].copy(),
                timestamp=self.time,
            )
            for p in range(2)
        )

    def step(self, duration_s: float) -> None:
        """Advance by ``duration_s`` in whole low-level ticks (a remainder carries over)."""
        tick = self.config.tick_s
        total = duration_s + self._carry_s
        n_ticks = int(math.floor(total / tick + 1e-9))
        self._carry_s = max(0.0, total - n_ticks * tick)
        for _ in range(n_ticks):
            self.data.qfrc_applied[self._pad_dof] = self._wrenches()
            for _ in range(self.options.substeps_per_tick):
                mujoco.mj_step(self.model, self.data)
            self._forces[:] = self._contact_forces()

    def _wrenches(self) -> np.ndarray:
        """The controllers' wrenches for the next tick, driven as ``FabricTablePhysics`` does."""
        c = self.config
        (low_x, low_y, _), (high_x, high_y, _) = c.workspace_min, c.workspace_max
        poses = self.data.qpos[self._pad_qpos]
        twists = self.data.qvel[self._pad_dof]
        wrenches = np.zeros((2, 4))
        for p in range(2):
            vx, vy, wz = self._twist(p)
            sx, sy, syaw = self._setpoints[p] + np.array([vx, vy, wz]) * c.tick_s
            if not low_x <= sx <= high_x:
                sx, vx = min(max(sx, low_x), high_x), 0.0
            if not low_y <= sy <= high_y:
                sy, vy = min(max(sy, low_y), high_y), 0.0
            self._setpoints[p] = (sx, sy, syaw)
            wrenches[p] = self.pad_controllers[p].wrench(
                poses[p].copy(),
                twists[p].copy(),
                np.array((sx, sy, c.hover_height_m, syaw)),
                np.array((vx, vy, 0.0, wz)),
                float(self._forces[p, 2]),
                float(min(self._commands[p].fz, c.max_force_n)),
            )
        return wrenches

    def _twist(self, p: int) -> tuple[float, float, float]:
        """This tick's commanded ``(v_x, v_y, ω_z)`` of pad ``p`` (a profile sample by sample)."""
        command = self._commands[p]
        if command.profile is None or not len(command.profile):
            return command.vx, command.vy, command.wz
        index = min(self._profile_index[p], len(command.profile) - 1)
        self._profile_index[p] += 1
        vx, vy, wz = command.profile[index, :3].tolist()
        return vx, vy, wz

    def _contact_forces(self) -> np.ndarray:
        """(2, 3) sum of the contact forces on each pad's geoms, in Σw."""
        forces = np.zeros((2, 3))
        wrench = np.zeros(6)
        for i in range(self.data.ncon):
            contact = self.data.contact[i]
            bodies = [self.model.geom_bodyid[g] if g >= 0 else -1 for g in contact.geom]
            for p in range(2):
                if bodies[1] == self._pad_body[p]:
                    sign = 1.0
                elif bodies[0] == self._pad_body[p]:
                    sign = -1.0
                else:
                    continue
                mujoco.mj_contactForce(self.model, self.data, i, wrench)
                forces[p] += sign * contact.frame.reshape(3, 3).T @ wrench[:3]
        return forces
