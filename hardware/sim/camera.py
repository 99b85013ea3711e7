"""The simulated top-down RGB-D camera (an L515-like depth camera above the table).

:class:`SimCamera` implements :class:`~hardware.interfaces.RgbdCamera`: each :meth:`SimCamera.read`
renders the scene it watches at the scene's current sim time with the numba rasteriser of
:mod:`hardware.sim.render` and applies a seeded sensor model (:class:`CameraNoise`): Gaussian depth
noise, depth quantisation, a working range, dropouts at depth edges, random missing returns and
Gaussian colour noise. The noise is read from seeded noise fields at an offset hashed from (seed,
sim time), so a frame is a pure function of the scene, the time and the seed: reading twice at the
same sim time gives the same frame, and the same episode gives the same frames on every run.
An optional :class:`~hardware.sim.randomisation.DomainRandomisation` (off by default) draws each
frame's colours, textures, lighting and a jitter of the camera's pose from a generator seeded the
same way; off, every frame is exactly the frame of the fixed appearance.

The clean render, with its ground-truth label image, is privileged simulator state: the camera
keeps it off :class:`~hardware.interfaces.RgbdFrame`; :class:`~hardware.sim.world.SimWorld`
exposes it as ground truth.

:func:`project` and :func:`deproject` are the pinhole maths between Σw and pixels for any
``(intrinsics, camera_to_world)`` pair, e.g. that of a frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit

from hardware.charuco_board import CharucoBoardConfig
from hardware.interfaces import CameraIntrinsics, ConnectionContext, RgbdFrame
from hardware.sim.board_texture import board_texture
from hardware.sim.randomisation import DomainRandomisation
from hardware.sim.render import Renderer, RenderResult, Shading
from hardware.sim.shapes import SurfaceMesh

_U64 = np.uint64
_MAX_RGB_STD = 40.0  # colour noise is stored as int8


def _vector3(value: object, name: str) -> tuple[float, float, float]:
    array = np.asarray(value, dtype=float)
    if array.shape != (3,) or not np.isfinite(array).all():
        raise ValueError(f"{name} must be a finite 3-vector, got {value}")
    return tuple(float(v) for v in array)


def look_at(position: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world pose of a camera at ``position`` looking at ``target``.

    The camera frame is the usual optical one (x right, y down in the image, z along the optical
    axis); ``up`` is the world direction that appears towards the top of the image.

    Returns:
        (4, 4) homogeneous camera-to-world transform.
    """
    position, target, up = (np.asarray(v, dtype=float) for v in (position, target, up))
    z = target - position
    if np.linalg.norm(z) == 0:
        raise ValueError("camera target must differ from its position")
    z /= np.linalg.norm(z)
    up_in_image = up - np.dot(up, z) * z
    if np.linalg.norm(up_in_image) < 1e-9:
        raise ValueError(f"camera up {up} must not be parallel to the optical axis {z}")
    y = -up_in_image / np.linalg.norm(up_in_image)
    x = np.cross(y, z)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, position
    return pose


def project(
    points_world: np.ndarray, intrinsics: CameraIntrinsics, camera_to_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates and depth of world points.

    Args:
        points_world: (N, 3) points in Σw.
        intrinsics: the camera's intrinsics.
        camera_to_world: (4, 4) the camera's pose.

    Returns:
        ``(uv, depth)``: (N, 2) pixel coordinates ``(u, v)`` (column, row; pixel centres at
        integers) and (N,) depth along the optical axis in metres (<= 0 behind the camera).
    """
    points = np.atleast_2d(np.asarray(points_world, dtype=float))
    rotation, origin = camera_to_world[:3, :3], camera_to_world[:3, 3]
    camera = (points - origin) @ rotation
    z = camera[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.fx * camera[:, 0] / z + intrinsics.cx
        v = intrinsics.fy * camera[:, 1] / z + intrinsics.cy
    return np.stack([u, v], axis=1), z


def deproject(
    u: np.ndarray,
    v: np.ndarray,
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    camera_to_world: np.ndarray,
) -> np.ndarray:
    """World points seen at pixels ``(u, v)`` with the given depth along the optical axis.

    Args:
        u: pixel columns (any shape).
        v: pixel rows (same shape).
        depth: depth in metres (same shape).
        intrinsics: the camera's intrinsics.
        camera_to_world: (4, 4) the camera's pose.

    Returns:
        (..., 3) points in Σw, with the shape of the inputs plus a trailing 3.
    """
    u, v, depth = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (u, v, depth)))
    camera = np.stack(
        [
            (u - intrinsics.cx) / intrinsics.fx * depth,
            (v - intrinsics.cy) / intrinsics.fy * depth,
            depth,
        ],
        axis=-1,
    )
    return camera @ camera_to_world[:3, :3].T + camera_to_world[:3, 3]


@dataclass(frozen=True)
class CameraNoise:
    """Sensor model applied to every frame.

    Attributes:
        depth_std: standard deviation of the Gaussian depth noise, metres.
        depth_quantum: depth resolution, metres (the L515's depth unit is 0.25 mm); 0 disables.
        min_range: returns nearer than this are missing, metres.
        max_range: returns farther than this are missing, metres.
        edge_threshold: a pixel whose depth differs from a 4-neighbour's by more than this, or
            that borders a pixel without return, lies on a depth edge, metres.
        edge_dropout: probability that a depth-edge pixel has no return.
        missing: probability that any pixel has no return.
        rgb_std: standard deviation of the Gaussian per-channel colour noise, 0-255 levels
            (rounded to integers, at most 40).
    """

    depth_std: float = 0.001
    depth_quantum: float = 0.00025
    min_range: float = 0.25
    max_range: float = 9.0
    edge_threshold: float = 0.01
    edge_dropout: float = 0.5
    missing: float = 0.002
    rgb_std: float = 2.0

    def __post_init__(self) -> None:
        for name in ("depth_std", "depth_quantum", "min_range", "rgb_std"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.max_range <= self.min_range:
            raise ValueError(
                f"max_range must exceed min_range, got {self.max_range} <= {self.min_range}"
            )
        if self.edge_threshold <= 0:
            raise ValueError(f"edge_threshold must be positive, got {self.edge_threshold}")
        if self.rgb_std > _MAX_RGB_STD:
            raise ValueError(f"rgb_std must be <= {_MAX_RGB_STD} levels, got {self.rgb_std}")
        for name in ("edge_dropout", "missing"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(
                    f"{name} must be a probability in [0, 1], got {getattr(self, name)}"
                )

    @classmethod
    def noiseless(cls) -> CameraNoise:
        """A perfect sensor: exact depth everywhere within range, clean colour."""
        return cls(
            depth_std=0.0,
            depth_quantum=0.0,
            min_range=0.0,
            edge_dropout=0.0,
            missing=0.0,
            rgb_std=0.0,
        )


@dataclass(frozen=True)
class CameraConfig:
    """A pinhole RGB-D camera looking at the table (defaults: L515-like, 1 m above the origin).

    Attributes:
        width: image width, pixels.
        height: image height, pixels.
        fov_x_deg: horizontal field of view, degrees.
        fov_y_deg: vertical field of view, degrees.
        position: (3,) optical centre in Σw, metres.
        target: (3,) a point on the optical axis in Σw, metres.
        up: (3,) world direction that appears towards the top of the image.
        near: near plane of the renderer, metres.
        noise: the sensor model.
        shading: colours and lighting of the RGB image.
        board: a ChArUco calibration board lying on the table where the camera sees the table
            (None: the plain table; ``rtff calibrate-camera`` places one).
        randomisation: per-frame domain randomisation of the appearance and the pose (None: the
            fixed ``shading`` and pose, every frame).
    """

    width: int = 640
    height: int = 480
    fov_x_deg: float = 70.0
    fov_y_deg: float = 55.0
    position: tuple[float, float, float] = (0.0, 0.0, 1.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    near: float = 0.05
    noise: CameraNoise = field(default_factory=CameraNoise)
    shading: Shading = field(default_factory=Shading)
    board: CharucoBoardConfig | None = None
    randomisation: DomainRandomisation | None = None

    def __post_init__(self) -> None:
        for name in ("position", "target", "up"):
            object.__setattr__(self, name, _vector3(getattr(self, name), name))
        if self.near <= 0:
            raise ValueError(f"near must be positive, got {self.near}")
        CameraIntrinsics.from_fov(self.width, self.height, self.fov_x_deg, self.fov_y_deg)
        look_at(self.position, self.target, self.up)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole intrinsics from the image size and field of view."""
        return CameraIntrinsics.from_fov(self.width, self.height, self.fov_x_deg, self.fov_y_deg)

    @property
    def camera_to_world(self) -> np.ndarray:
        """(4, 4) camera pose in Σw."""
        return look_at(self.position, self.target, self.up)


class SceneSource(Protocol):
    """What a :class:`SimCamera` watches."""

    @property
    def time(self) -> float:
        """Current sim time, seconds."""

    @property
    def revision(self) -> int:
        """A counter that changes whenever the scene may have changed (keys the render cache)."""

    def meshes(self) -> Sequence[SurfaceMesh]:
        """The scene's moving meshes, nearest to the camera first where possible (cheaper)."""

    def static_meshes(self) -> Sequence[SurfaceMesh]:
        """Meshes that never move, behind the others (the table): the same objects every call."""


@dataclass(frozen=True)
class StaticScene:
    """A fixed scene at a fixed time, for standalone cameras and tests."""

    surfaces: tuple[SurfaceMesh, ...]
    time: float = 0.0
    revision: int = 0

    def meshes(self) -> Sequence[SurfaceMesh]:  # noqa: D102
        return self.surfaces

    def static_meshes(self) -> Sequence[SurfaceMesh]:  # noqa: D102
        return ()


class SimCamera(ConnectionContext):
    """A simulated RGB-D camera (implements :class:`~hardware.interfaces.RgbdCamera`).

    Args:
        config: intrinsics, pose, sensor model, shading and randomisation.
        scene: what the camera sees and the sim clock.
        seed: seed of the sensor noise and of the randomised appearance.

    Attributes:
        camera_to_world: (4, 4) the camera's pose in Σw: the config's, or with a pose jitter
            the true pose of the latest render (what its frame carries).
    """

    def __init__(self, config: CameraConfig, scene: SceneSource, seed: int = 0) -> None:
        self.config = config
        self.intrinsics = config.intrinsics
        self.camera_to_world = config.camera_to_world
        self._scene = scene
        self._seed = int(seed)
        self._texture = (
            None if config.board is None else board_texture(config.board, config.shading)
        )
        self._renderer = Renderer(
            self.intrinsics, self.camera_to_world, config.shading, config.near, self._texture
        )
        self._noise = _NoiseModel(config.noise, config.height, config.width, self._seed)
        self._connected = False
        self._cache: tuple[int, RenderResult, np.ndarray] | None = None

    def connect(self) -> None:  # noqa: D102
        self._connected = True

    def is_connected(self) -> bool:  # noqa: D102
        return self._connected

    def disconnect(self) -> None:  # noqa: D102
        self._connected = False

    def read(self) -> RgbdFrame:
        """Render, add sensor noise, and return the frame at the scene's current sim time.

        Raises:
            RuntimeError: if the camera is not connected.
        """
        if not self._connected:
            raise RuntimeError("SimCamera.read() needs a connected camera: call connect() first")
        clean = self.render()
        time = float(self._scene.time)
        return RgbdFrame(
            *self._noise.apply(clean.depth, clean.rgb, time),
            self.intrinsics,
            self._cache[2].copy(),
            time,
        )

    def render(self) -> RenderResult:
        """The clean render of the current scene, with labels: privileged simulator state.

        Cached per scene revision, so a frame and its ground truth come from one render. With
        randomisation, the render draws the frame's appearance and moves
        :attr:`camera_to_world` to the frame's jittered pose.
        """
        revision = self._scene.revision
        if self._cache is None or self._cache[0] != revision:
            scene = self._scene
            randomisation = self.config.randomisation
            if randomisation is None:
                result = self._renderer.render(scene.meshes(), scene.static_meshes())
            else:
                result = self._randomised(randomisation, scene)
            self._cache = (revision, result, self.camera_to_world)
        return self._cache[1]

    def _randomised(self, randomisation: DomainRandomisation, scene: SceneSource) -> RenderResult:
        """A render with the appearance drawn for (seed, sim time) from the nominal one."""
        key = int(_frame_key(self._seed, float(scene.time)))
        rng = np.random.default_rng([self._seed & 0xFFFFFFFFFFFFFFFF, 0xD0A1, key])
        config = self.config
        appearance = randomisation.draw(rng, config.shading, config.camera_to_world)
        renderer = Renderer(
            self.intrinsics,
            appearance.camera_to_world,
            appearance.shading,
            config.near,
            self._texture,
        )
        result = renderer.render(scene.meshes(), scene.static_meshes())
        appearance.apply(result, self.intrinsics)
        self.camera_to_world = appearance.camera_to_world
        return result

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates and depth of world points (see :func:`project`)."""
        return project(points_world, self.intrinsics, self.camera_to_world)

    def deproject(self, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """World points at pixels ``(u, v)`` and depth (see :func:`deproject`)."""
        return deproject(u, v, depth, self.intrinsics, self.camera_to_world)


class _NoiseModel:
    """Applies :class:`CameraNoise` from seeded noise fields twice the image size.

    Each frame reads the fields at an offset hashed from (seed, sim time in microseconds), so a
    frame's noise is a pure function of the seed and the time, and drawing it costs a few loads
    per pixel rather than fresh random numbers.
    """

    def __init__(self, noise: CameraNoise, height: int, width: int, seed: int) -> None:
        self.noise = noise
        self.seed = seed
        self.shape = (height, width)
        rng = np.random.default_rng([seed, 0x5EED])
        fields = (2 * height, 2 * width)
        self.gaussian = rng.standard_normal(fields, dtype=np.float32)
        self.missing = rng.random(fields, dtype=np.float32)
        self.edge = rng.random(fields, dtype=np.float32)
        colour = rng.standard_normal((fields[0], 3 * fields[1]), dtype=np.float32) * noise.rgb_std
        self.colour = np.clip(np.round(colour), -127, 127).astype(np.int8)

    def apply(
        self, depth: np.ndarray, rgb: np.ndarray, time: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Noisy ``(rgb, depth)`` copies of a clean render at sim time ``time``."""
        height, width = self.shape
        key = _frame_key(self.seed, time)
        row, col = int(key % np.uint64(height)), int((key >> np.uint64(32)) % np.uint64(width))
        n = self.noise
        noisy_depth = np.empty_like(depth)
        noisy_rgb = np.empty_like(rgb)
        _noisy_depth(
            depth,
            self.gaussian[row : row + height, col : col + width],
            self.missing[row : row + height, col : col + width],
            self.edge[row : row + height, col : col + width],
            n.depth_std,
            n.depth_quantum,
            n.min_range,
            n.max_range,
            n.edge_threshold,
            n.edge_dropout,
            n.missing,
            noisy_depth,
        )
        _noisy_colour(
            rgb.reshape(height, 3 * width),
            self.colour[row : row + height, 3 * col : 3 * (col + width)],
            noisy_rgb.reshape(height, 3 * width),
        )
        return noisy_rgb, noisy_depth


@njit(cache=True, nogil=True)
def _mix(x: np.uint64) -> np.uint64:
    """The splitmix64 finaliser: a bijective 64-bit hash."""
    x = (x ^ (x >> _U64(30))) * _U64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> _U64(27))) * _U64(0x94D049BB133111EB)
    return x ^ (x >> _U64(31))


@njit(cache=True, nogil=True)
def _hash_pair(a: np.uint64, b: np.uint64) -> np.uint64:
    return _mix(_mix(a + _U64(0x9E3779B97F4A7C15)) ^ b)


def _frame_key(seed: int, time: float) -> np.uint64:
    """A hash of the seed and the sim time in microseconds."""
    mask = 0xFFFFFFFFFFFFFFFF
    return np.uint64(_hash_pair(_U64(seed & mask), _U64(int(round(time * 1e6)) & mask)))


@njit(cache=True, nogil=True, error_model="numpy")
def _noisy_depth(
    depth: np.ndarray,
    gaussian: np.ndarray,
    missing_draw: np.ndarray,
    edge_draw: np.ndarray,
    std: float,
    quantum: float,
    min_range: float,
    max_range: float,
    edge_threshold: float,
    edge_dropout: float,
    missing: float,
    out: np.ndarray,
) -> None:
    height, width = depth.shape
    std32 = np.float32(std)
    quantum32 = np.float32(quantum)
    inv_quantum = np.float32(1.0 / quantum if quantum > 0.0 else 0.0)
    threshold = np.float32(edge_threshold)
    lo, hi = np.float32(min_range), np.float32(max_range)
    p_edge, p_missing = np.float32(edge_dropout), np.float32(missing)
    jump = np.empty(width, dtype=np.float32)
    # row by row in simple passes the compiler can vectorise, and with `&` rather than `and`:
    # the random draws would make every branch a coin flip for the CPU
    for yi in range(height):
        row = depth[yi]
        above = depth[max(yi - 1, 0)]
        below = depth[min(yi + 1, height - 1)]
        g, m, e, o = gaussian[yi], missing_draw[yi], edge_draw[yi], out[yi]
        # the largest depth step to a 4-neighbour; a missing one (0 m) is a jump of the full depth
        for xi in range(width):
            jump[xi] = max(abs(above[xi] - row[xi]), abs(below[xi] - row[xi]))
        if width > 1:
            jump[0] = max(jump[0], abs(row[1] - row[0]))
            jump[width - 1] = max(jump[width - 1], abs(row[width - 2] - row[width - 1]))
        for xi in range(1, width - 1):
            jump[xi] = max(jump[xi], max(abs(row[xi - 1] - row[xi]), abs(row[xi + 1] - row[xi])))
        for xi in range(width):
            o[xi] = row[xi] + std32 * g[xi]
        if quantum > 0.0:
            for xi in range(width):
                o[xi] = np.floor(o[xi] * inv_quantum + np.float32(0.5)) * quantum32
        for xi in range(width):
            z = o[xi]
            dropped = (jump[xi] > threshold) & (e[xi] < p_edge)
            keep = (row[xi] > 0.0) & (m[xi] >= p_missing) & (z >= lo) & (z <= hi) & ~dropped
            o[xi] = z if keep else np.float32(0.0)


@njit(cache=True, nogil=True)
def _noisy_colour(rgb: np.ndarray, noise: np.ndarray, out: np.ndarray) -> None:
    height, width = rgb.shape
    for yi in range(height):
        row, n, o = rgb[yi], noise[yi], out[yi]
        for xi in range(width):
            o[xi] = min(max(np.int16(row[xi]) + np.int16(n[xi]), 0), 255)
