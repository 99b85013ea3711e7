"""Seeded domain randomisation of the simulated camera's appearance (off by default).

A :class:`DomainRandomisation` on :attr:`hardware.sim.camera.CameraConfig.randomisation` makes
every frame of a :class:`~hardware.sim.camera.SimCamera` draw a fresh :class:`Appearance`: the
table, fabric, pad and arm-link colours, a procedural table texture (per-cell brightness noise),
an optional striped print in a second colour on the fabric, the lighting (ambient fraction,
overall intensity, light direction) and a jitter of the camera's pose. The draw is a pure
function of the camera's seed and the frame's sim time (like the sensor noise), so the same
episode gives the same frames on every run.

The pose jitter models mounting variation, not a calibration error: the view is rendered from the
jittered pose and the frame's ``camera_to_world`` is that true pose. The label image and depth
are those of the jittered view; colours, texture and lighting change neither.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hardware.interfaces import CameraIntrinsics
from hardware.sim.render import LABEL_FABRIC, LABEL_NONE, LABEL_TABLE, RenderResult, Shading

_TEXTURE_CELLS = 256  # the table texture's brightness grid repeats every this many cells


def _range(value: object, name: str, low: float, high: float | None = None) -> tuple[float, float]:
    """``value`` as a ``(low, high)`` pair within ``[low, high]``, or a one-line ValueError."""
    try:
        first, second = (float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (low, high) pair of numbers, got {value!r}") from None
    bound = f"[{low}, {high}]" if high is not None else f">= {low}"
    if not (np.isfinite(first) and np.isfinite(second)) or first > second:
        raise ValueError(f"{name} must be a finite (low, high) pair with low <= high, got {value}")
    if first < low or (high is not None and second > high):
        raise ValueError(f"{name} must lie within {bound}, got {value}")
    return first, second


@dataclass(frozen=True)
class DomainRandomisation:
    """Ranges of the camera's per-frame appearance (every draw is uniform over its range).

    Colours jitter around the camera's :class:`~hardware.sim.render.Shading`: each channel of an
    albedo moves by an integer drawn in ``[-jitter, jitter]`` levels (clipped to 0-255).

    Attributes:
        table_rgb_jitter: table-top colour jitter per channel, 0-255 levels.
        table_texture_contrast: the table texture's largest contrast in [0, 1): each frame
            scales the table's brightness by ``1 + c * n`` with ``c`` drawn in ``[0, this]``
            and ``n`` in [-1, 1] per square cell of the table top (0: a plain table).
        table_texture_cell_m: side of the table texture's cells on the table, metres.
        fabric_rgb_jitter: fabric colour jitter per channel, 0-255 levels.
        fabric_print_probability: probability in [0, 1] that a frame's fabric carries a print:
            stripes in a second colour (uniform over all colours) at a random angle, laid on the
            fabric in Σw (x, y), so a print does not follow the cloth's folds.
        fabric_print_period_m: ``(low, high)`` period of the print's stripes, metres.
        robot_rgb_jitter: colour jitter of the pads and the arm links per channel, 0-255 levels.
        ambient: ``(low, high)`` ambient fraction of the light in [0, 1] (the rest is the
            directional light's Lambert term).
        light_gain: ``(low, high)`` overall light intensity, a gain on every shaded pixel.
        light_tilt_deg: the light direction is drawn uniformly over directions within this
            angle of the vertical (+z), degrees in [0, 90).
        position_jitter_mm: each axis of the camera's position moves by up to this, mm.
        rotation_jitter_deg: each axis of a rotation vector in the camera frame (applied to the
            camera's orientation) is drawn up to this, degrees.
    """

    table_rgb_jitter: int = 40
    table_texture_contrast: float = 0.15
    table_texture_cell_m: float = 0.02
    fabric_rgb_jitter: int = 60
    fabric_print_probability: float = 0.5
    fabric_print_period_m: tuple[float, float] = (0.01, 0.05)
    robot_rgb_jitter: int = 30
    ambient: tuple[float, float] = (0.2, 0.6)
    light_gain: tuple[float, float] = (0.75, 1.25)
    light_tilt_deg: float = 45.0
    position_jitter_mm: float = 10.0
    rotation_jitter_deg: float = 1.0

    def __post_init__(self) -> None:
        for name in ("table_rgb_jitter", "fabric_rgb_jitter", "robot_rgb_jitter"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or not 0 <= value <= 255:
                raise ValueError(f"{name} must be an integer in [0, 255] levels, got {value}")
        if not 0.0 <= self.table_texture_contrast < 1.0:
            raise ValueError(
                f"table_texture_contrast must lie in [0, 1), got {self.table_texture_contrast}"
            )
        if not self.table_texture_cell_m > 0:
            raise ValueError(
                f"table_texture_cell_m must be positive, got {self.table_texture_cell_m}"
            )
        if not 0.0 <= self.fabric_print_probability <= 1.0:
            raise ValueError(
                "fabric_print_probability must be a probability in [0, 1], "
                f"got {self.fabric_print_probability}"
            )
        period = _range(self.fabric_print_period_m, "fabric_print_period_m", 0.0)
        if period[0] <= 0:
            raise ValueError(f"fabric_print_period_m must be positive, got {period}")
        object.__setattr__(self, "fabric_print_period_m", period)
        object.__setattr__(self, "ambient", _range(self.ambient, "ambient", 0.0, 1.0))
        object.__setattr__(self, "light_gain", _range(self.light_gain, "light_gain", 0.0))
        if self.light_gain[0] <= 0:
            raise ValueError(f"light_gain must be positive, got {self.light_gain}")
        if not 0.0 <= self.light_tilt_deg < 90.0:
            raise ValueError(f"light_tilt_deg must lie in [0, 90), got {self.light_tilt_deg}")
        for name in ("position_jitter_mm", "rotation_jitter_deg"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")

    def draw(
        self, rng: np.random.Generator, shading: Shading, camera_to_world: np.ndarray
    ) -> Appearance:
        """One frame's appearance around the nominal ``shading`` and camera pose."""

        def jitter(rgb: tuple[int, int, int], amount: int) -> tuple[int, int, int]:
            offset = rng.integers(-amount, amount + 1, size=3)
            return tuple(int(c) for c in np.clip(np.asarray(rgb) + offset, 0, 255))

        robot_offset = rng.integers(-self.robot_rgb_jitter, self.robot_rgb_jitter + 1, size=3)
        cos_tilt = rng.uniform(np.cos(np.radians(self.light_tilt_deg)), 1.0)
        azimuth = rng.uniform(0.0, 2.0 * np.pi)
        sin_tilt = np.sqrt(1.0 - cos_tilt**2)
        frame_shading = Shading(
            table_rgb=jitter(shading.table_rgb, self.table_rgb_jitter),
            fabric_rgb=jitter(shading.fabric_rgb, self.fabric_rgb_jitter),
            pad_rgb=tuple(int(c) for c in np.clip(np.add(shading.pad_rgb, robot_offset), 0, 255)),
            robot_rgb=tuple(
                int(c) for c in np.clip(np.add(shading.robot_rgb, robot_offset), 0, 255)
            ),
            paper_rgb=shading.paper_rgb,
            ink_rgb=shading.ink_rgb,
            light_direction=(sin_tilt * np.cos(azimuth), sin_tilt * np.sin(azimuth), cos_tilt),
            ambient=rng.uniform(*self.ambient),
            weave_period=shading.weave_period,
            weave_contrast=shading.weave_contrast,
        )
        pose = np.array(camera_to_world, dtype=float)
        pose[:3, 3] += rng.uniform(-1.0, 1.0, 3) * self.position_jitter_mm / 1000.0
        turn = rng.uniform(-1.0, 1.0, 3) * np.radians(self.rotation_jitter_deg)
        pose[:3, :3] = pose[:3, :3] @ Rotation.from_rotvec(turn).as_matrix()
        printed = rng.random() < self.fabric_print_probability
        return Appearance(
            shading=frame_shading,
            camera_to_world=pose,
            light_gain=rng.uniform(*self.light_gain),
            table_contrast=rng.uniform(0.0, self.table_texture_contrast),
            table_cell_m=self.table_texture_cell_m,
            table_cells=rng.uniform(-1.0, 1.0, (_TEXTURE_CELLS, _TEXTURE_CELLS)),
            print_rgb=tuple(int(c) for c in rng.integers(0, 256, size=3)) if printed else None,
            print_period_m=rng.uniform(*self.fabric_print_period_m),
            print_angle=rng.uniform(0.0, np.pi),
            print_phase=rng.uniform(0.0, 1.0),
        )


@dataclass(frozen=True)
class Appearance:
    """One frame's drawn appearance (see :meth:`DomainRandomisation.draw`).

    Attributes:
        shading: the frame's colours and lighting, rendered by the rasteriser.
        camera_to_world: (4, 4) the jittered (true) pose of the camera.
        light_gain: gain on every shaded pixel.
        table_contrast: contrast of the table texture.
        table_cell_m: side of the table texture's cells, metres.
        table_cells: (256, 256) brightness noise in [-1, 1] of the cells (repeating).
        print_rgb: colour of the fabric's stripes (None: no print).
        print_period_m: period of the stripes, metres.
        print_angle: direction of the stripes' normal in the table plane, radians.
        print_phase: offset of the stripes in periods.
    """

    shading: Shading
    camera_to_world: np.ndarray
    light_gain: float
    table_contrast: float
    table_cell_m: float
    table_cells: np.ndarray
    print_rgb: tuple[int, int, int] | None
    print_period_m: float
    print_angle: float
    print_phase: float

    def apply(self, result: RenderResult, intrinsics: CameraIntrinsics) -> None:
        """Lay the light gain, the table texture and the fabric's print into ``result.rgb``."""
        labels, rgb = result.labels, result.rgb
        v, u = np.nonzero(labels != LABEL_NONE)
        colour = rgb[v, u].astype(float) * self.light_gain
        surface = labels[v, u]
        on_plane = (surface == LABEL_TABLE) | (surface == LABEL_FABRIC)
        depth = result.depth[v, u][on_plane].astype(float)
        camera = np.column_stack(
            [
                (u[on_plane] - intrinsics.cx) / intrinsics.fx * depth,
                (v[on_plane] - intrinsics.cy) / intrinsics.fy * depth,
                depth,
            ]
        )
        xy = camera @ self.camera_to_world[:2, :3].T + self.camera_to_world[:2, 3]
        table = surface[on_plane] == LABEL_TABLE
        gains = np.ones((len(xy), 3))
        if self.table_contrast > 0:
            cells = np.floor(xy[table] / self.table_cell_m).astype(np.int64) % _TEXTURE_CELLS
            noise = self.table_cells[cells[:, 0], cells[:, 1]]
            gains[table] = (1.0 + self.table_contrast * noise)[:, None]
        if self.print_rgb is not None:
            normal = np.array([np.cos(self.print_angle), np.sin(self.print_angle)])
            stripe = (xy @ normal / self.print_period_m + self.print_phase) % 1.0 < 0.5
            ratio = np.asarray(self.print_rgb, float) / np.maximum(self.shading.fabric_rgb, 1)
            gains[~table & stripe] = ratio
        colour[on_plane] *= gains
        rgb[v, u] = np.minimum(255.0, colour + 0.5).astype(np.uint8)
