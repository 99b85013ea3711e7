"""Hardware interfaces and the value types that cross them.

Everything above the hardware layer talks to a robot through the Protocols here, so the
simulator (``hardware/sim``) and real drivers (``hardware/real``) are interchangeable. The value
types carry only what a real robot can measure or accept: privileged simulator state (the true
mesh, contact flags) is reached through the simulated world, never through these interfaces.
The bare geometry of a panel (:class:`PanelGeometry`) is here too, so that the simulator is built
from it without knowing the perception layer's template.

Conventions (SI, world frame Σw with z up and the table top at z = 0):

* An arm's pose is ``position`` (x, y, z) in metres and ``orientation`` (roll, pitch, yaw) in
  radians of its end-effector (the pressing pad).
* Its wrench is what the environment exerts on the end-effector, as a wrist F/T sensor reports it:
  ``force`` (N) and ``torque`` (N m). A pad pressing down on the table feels a positive ``F_z``.
* A command is the method's action ``a_i = [v_x, v_y, ω_z, F_z^d]``: planar velocity (m/s), yaw
  rate (rad/s) and the desired downward pressing force (N). ``F_z^d > 0`` presses with that force;
  ``F_z^d == 0`` lifts the pad to its hover height so it moves freely in the air.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import TracebackType
from typing import Protocol, runtime_checkable

import numpy as np

ARM_SIDES = ("left", "right")


def _vector(values: object, size: int, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).reshape(-1)
    if array.shape != (size,):
        raise ValueError(f"{name} must have {size} elements, got shape {np.shape(values)}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array}")
    return array


@dataclass(frozen=True)
class ArmState:
    """Proprioceptive state ``m_i`` of one end-effector: its 6D pose and 6D wrench.

    Attributes:
        position: (3,) pad position in Σw, metres.
        orientation: (3,) roll, pitch, yaw in radians.
        force: (3,) force the environment exerts on the pad, N (pressing gives ``force[2] > 0``).
        torque: (3,) torque the environment exerts on the pad, N m.
        timestamp: time of the measurement in seconds (sim time in simulation).
    """

    position: np.ndarray
    orientation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    torque: np.ndarray = field(default_factory=lambda: np.zeros(3))
    timestamp: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position", "orientation", "force", "torque"):
            object.__setattr__(self, name, _vector(getattr(self, name), 3, name))

    @property
    def yaw(self) -> float:
        """Yaw angle of the pad about z, radians."""
        return float(self.orientation[2])

    @property
    def fz(self) -> float:
        """Vertical contact force ``F_z`` in newtons (positive while pressing)."""
        return float(self.force[2])

    def as_vector(self) -> np.ndarray:
        """The 12-vector ``m_i = [x, y, z, roll, pitch, yaw, f_x, f_y, f_z, τ_x, τ_y, τ_z]``."""
        return np.concatenate([self.position, self.orientation, self.force, self.torque])

    @classmethod
    def from_vector(cls, vector: np.ndarray, timestamp: float = 0.0) -> ArmState:
        """Build a state from the 12-vector of :meth:`as_vector`."""
        v = _vector(vector, 12, "arm state vector")
        return cls(v[0:3], v[3:6], v[6:9], v[9:12], timestamp)


@dataclass(frozen=True)
class DualArmState:
    """State ``m_t`` of both end-effectors."""

    left: ArmState
    right: ArmState

    def as_vector(self) -> np.ndarray:
        """The 24-vector ``m_t = [m_L, m_R]``."""
        return np.concatenate([self.left.as_vector(), self.right.as_vector()])

    @classmethod
    def from_vector(cls, vector: np.ndarray, timestamp: float = 0.0) -> DualArmState:
        """Build a dual state from the 24-vector of :meth:`as_vector`."""
        v = _vector(vector, 24, "dual-arm state vector")
        return cls(ArmState.from_vector(v[:12], timestamp), ArmState.from_vector(v[12:], timestamp))

    def side(self, name: str) -> ArmState:
        """The state of the ``"left"`` or ``"right"`` arm."""
        if name not in ARM_SIDES:
            raise ValueError(f"arm side must be one of {ARM_SIDES}, got {name!r}")
        return self.left if name == "left" else self.right


@dataclass(frozen=True)
class ArmCommand:
    """One arm's action ``a_i = [v_x, v_y, ω_z, F_z^d]``.

    Attributes:
        vx: planar velocity along x, m/s.
        vy: planar velocity along y, m/s.
        wz: yaw rate, rad/s.
        fz: desired downward pressing force, N; 0 lifts the pad to hover height.
        profile: optional (K, 3) jerk-limited twist samples ``(v_x, v_y, ω_z)`` that spread this
            command over one control period at the arm's low-level rate (what the controller's
            smoothers produce). An arm follows them sample by sample and then holds the last;
            without a profile it holds ``(vx, vy, wz)`` for the period. Not part of the action
            vector.
    """

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0
    fz: float = 0.0
    profile: np.ndarray | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        values = _vector([self.vx, self.vy, self.wz, self.fz], 4, "arm command")
        if values[3] < 0.0:
            raise ValueError(f"desired force fz must be >= 0 N (0 lifts the pad), got {values[3]}")
        for name, value in zip(("vx", "vy", "wz", "fz"), values, strict=True):
            object.__setattr__(self, name, float(value))
        if self.profile is not None:
            profile = np.asarray(self.profile, dtype=float)
            if profile.ndim != 2 or profile.shape[1] != 3 or not np.all(np.isfinite(profile)):
                raise ValueError(f"profile must be finite (K, 3) twists, got shape {profile.shape}")
            object.__setattr__(self, "profile", profile)

    @property
    def presses(self) -> bool:
        """Whether the command asks the pad to press on the table."""
        return self.fz > 0.0

    def as_vector(self) -> np.ndarray:
        """The 4-vector ``[v_x, v_y, ω_z, F_z^d]``."""
        return np.array([self.vx, self.vy, self.wz, self.fz])

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> ArmCommand:
        """Build a command from the 4-vector of :meth:`as_vector`."""
        v = _vector(vector, 4, "arm command vector")
        return cls(*v.tolist())


@dataclass(frozen=True)
class DualArmCommand:
    """The joint action ``a_t = [a_L, a_R]``."""

    left: ArmCommand = field(default_factory=ArmCommand)
    right: ArmCommand = field(default_factory=ArmCommand)

    def as_vector(self) -> np.ndarray:
        """The 8-vector ``a_t``."""
        return np.concatenate([self.left.as_vector(), self.right.as_vector()])

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> DualArmCommand:
        """Build a dual command from the 8-vector of :meth:`as_vector`."""
        v = _vector(vector, 8, "dual-arm command vector")
        return cls(ArmCommand.from_vector(v[:4]), ArmCommand.from_vector(v[4:]))


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a depth camera, pixels.

    A camera-frame point (x, y, z) with z along the optical axis projects to
    ``u = fx x / z + cx``, ``v = fy y / z + cy``.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_fov(cls, width: int, height: int, fov_x_deg: float, fov_y_deg: float):
        """Intrinsics of a centred pinhole with the given horizontal and vertical field of view."""
        if not (0 < fov_x_deg < 180 and 0 < fov_y_deg < 180):
            raise ValueError(
                f"field of view must lie in (0, 180) deg, got {fov_x_deg}, {fov_y_deg}"
            )
        fx = width / (2.0 * np.tan(np.radians(fov_x_deg) / 2.0))
        fy = height / (2.0 * np.tan(np.radians(fov_y_deg) / 2.0))
        return cls(width, height, fx, fy, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class RgbdFrame:
    """One RGB-D frame, registered so that RGB and depth share the pixel grid.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        depth: (H, W) float32 depth along the optical axis in metres; 0 where there is no return.
        intrinsics: the camera's intrinsics.
        camera_to_world: (4, 4) homogeneous transform from the camera frame to Σw.
        timestamp: capture time in seconds.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    camera_to_world: np.ndarray
    timestamp: float = 0.0

    def __post_init__(self) -> None:
        shape = (self.intrinsics.height, self.intrinsics.width)
        if self.rgb.shape != (*shape, 3) or self.rgb.dtype != np.uint8:
            raise ValueError(
                f"rgb must be uint8 of shape {(*shape, 3)}, got {self.rgb.dtype} {self.rgb.shape}"
            )
        if self.depth.shape != shape or self.depth.dtype != np.float32:
            raise ValueError(
                f"depth must be float32 of shape {shape}, got {self.depth.dtype} {self.depth.shape}"
            )
        if np.shape(self.camera_to_world) != (4, 4):
            raise ValueError(f"camera_to_world must be 4x4, got {np.shape(self.camera_to_world)}")


@runtime_checkable
class PanelGeometry(Protocol):
    """The bare mesh of a fabric panel that the simulator is built from.

    A flat, triangulated panel in its own frame (metres, z = 0); a simulated cloth, its
    initial states and its manipulations are made from these arrays alone, and every mesh of
    the panel shares the order of :attr:`vertices`.
    :class:`perception.template.TemplateMesh` is one (it adds the outline, keypoints and more,
    which the simulator never reads).
    """

    @property
    def vertices(self) -> np.ndarray:
        """(N, 3) rest positions, metres, z = 0."""

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) counter-clockwise vertex indices of the triangles."""

    @property
    def edges(self) -> np.ndarray:
        """(E, 2) unique undirected edges ``i < j``."""

    @property
    def is_boundary(self) -> np.ndarray:
        """(N,) whether each vertex lies on the panel's outline."""


class _Connection(Protocol):
    def connect(self) -> None:
        """Open the connection; idempotent."""

    def is_connected(self) -> bool:
        """Whether the device is connected."""

    def disconnect(self) -> None:
        """Close the connection, leaving the device safe; idempotent."""

    def __enter__(self): ...

    def __exit__(self, exc_type, exc, tb) -> None: ...


@runtime_checkable
class Arm(_Connection, Protocol):
    """One end-effector under impedance control."""

    def read(self) -> ArmState:
        """The latest state of the arm."""

    def send(self, command: ArmCommand) -> None:
        """Command the arm for the next control period."""


@runtime_checkable
class DualArm(_Connection, Protocol):
    """Both end-effectors, commanded together each control tick."""

    def read(self) -> DualArmState:
        """The latest state of both arms."""

    def send(self, command: DualArmCommand) -> None:
        """Command both arms for the next control period."""


@runtime_checkable
class RgbdCamera(_Connection, Protocol):
    """A registered RGB-D camera.

    A camera takes no commands, so unlike the arms it has no ``send``.
    """

    def read(self) -> RgbdFrame:
        """The latest frame."""


class ConnectionContext:
    """Mixin that makes a device with ``connect``/``disconnect`` a context manager."""

    def __enter__(self):
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.disconnect()


class PairedDualArm(ConnectionContext):
    """A :class:`DualArm` built from two independent :class:`Arm` s."""

    def __init__(self, left: Arm, right: Arm) -> None:
        self.left = left
        self.right = right

    def connect(self) -> None:  # noqa: D102
        self.left.connect()
        self.right.connect()

    def is_connected(self) -> bool:  # noqa: D102
        return self.left.is_connected() and self.right.is_connected()

    def disconnect(self) -> None:  # noqa: D102
        try:
            self.left.disconnect()
        finally:
            self.right.disconnect()

    def read(self) -> DualArmState:  # noqa: D102
        return DualArmState(self.left.read(), self.right.read())

    def send(self, command: DualArmCommand) -> None:  # noqa: D102
        self.left.send(command.left)
        self.right.send(command.right)


@runtime_checkable
class PadController(Protocol):
    """The low-level law an arm runs at its low-level rate to realise an :class:`ArmCommand`.

    An arm whose own controller only takes pose setpoints (the simulated arms, a CAN bridge to a
    position-controlled arm) runs such a law internally. The concrete law is Cartesian impedance
    with force tracking in z (``control.impedance``); it is injected by whoever builds the arm, so
    the hardware layer depends on this Protocol only.

    Coordinates are the pad's generalised pose ``(x, y, z, yaw)`` and twist ``(ẋ, ẏ, ż, ω_z)``.
    """

    def wrench(
        self,
        pose: np.ndarray,
        twist: np.ndarray,
        setpoint_pose: np.ndarray,
        setpoint_twist: np.ndarray,
        measured_fz: float,
        desired_fz: float,
    ) -> np.ndarray:
        """Generalised force ``(F_x, F_y, F_z, τ_z)`` to apply to the pad, within the force limits.

        Args:
            pose: (4,) current pad pose.
            twist: (4,) current pad twist.
            setpoint_pose: (4,) smoothed pose setpoint (its z is ignored while pressing).
            setpoint_twist: (4,) smoothed twist setpoint.
            measured_fz: vertical contact force measured at the wrist, N (positive pressing).
            desired_fz: desired pressing force ``F_z^d``, N; 0 holds the pad at hover height.
        """


@runtime_checkable
class PadLawController(PadController, Protocol):
    """A :class:`PadController` whose ``wrench`` is :func:`hardware.pad_law.pad_wrench` with gains.

    The simulator runs such a law inside its compiled loop instead of calling ``wrench`` from
    Python every low-level tick (same results, bit for bit).
    """

    def pad_law_gains(self) -> np.ndarray:
        """The ``(GAINS,)`` gains of :mod:`hardware.pad_law` that ``wrench`` applies."""
