"""Random wrinkled initial states, made by randomised manipulations of the panel in the physics.

As in the method's data generation, a flat panel is manipulated and the settled result kept. The
panel starts flat at the requested pose (the template's neckline points to +y at yaw 0, so a
neckline orientation of 90° points it to -x) and undergoes a random sequence of privileged
manipulations (vertices pinned to kinematic targets, see
:meth:`FabricTablePhysics.pin <hardware.sim.physics.FabricTablePhysics.pin>`):

* **pinch-and-drag**: pinch a small patch, lift it a little, drag it across the table, lower it;
* **compress**: pinch two patches and slide them towards each other (the panel buckles);
* **shear**: pinch two patches and slide them in opposite directions across their join;
* **lift-and-drop**: lift a patch high, shift it and let go.

After the sequence and a settling period, the state is accepted only if it is visibly wrinkled
(flatness ``Φ`` between ``min_flatness`` and ``max_flatness``), not folded over on itself and
inside the field of view; otherwise the generator starts over from a flat panel
with the next random draws. "Folded" means a layer lying on another one: a triangle flipped in
the top view within ``fold_height_m`` of the table. A standing wrinkle that leans over also flips
triangles in the top view, but high above the table, and it stays (the policy can flatten it;
a fold it cannot, as in the method's protocol). The accepted state is finally moved rigidly in
the plane so that its centroid is at ``(x, y)`` and its best-fit planar rotation matches the
neckline orientation.
Everything is drawn from one seeded generator, so a seed gives bit-identical vertices.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hardware.interfaces import PanelGeometry
from hardware.sim.materials import FabricMaterial
from hardware.sim.physics import FabricTablePhysics, PhysicsConfig

MANIPULATIONS = ("pinch_drag", "compress", "shear", "lift_drop")
NECKLINE_ORIENTATIONS_DEG = (0.0, 90.0, 180.0, 270.0)
FLATNESS_TOLERANCE_M = 0.005  # the flatness metric's default tolerance (perception.metrics)


@dataclass(frozen=True)
class InitialStateConfig:
    """Parameters of the random initial-state generator (SI units).

    Attributes:
        min_manipulations: fewest manipulations per state.
        max_manipulations: most manipulations per state.
        manipulations: the kinds to draw from (see :data:`MANIPULATIONS`).
        pinch_radius_m: radius of a pinched patch, m.
        settle_s: free settling time after each manipulation, s.
        final_settle_s: settling time at the end, s.
        max_flatness: largest accepted flatness ``Φ`` (fraction of vertices within 5 mm of the
            table).
        min_flatness: smallest accepted flatness (rejects crumpled heaps).
        fold_height_m: a triangle flipped in the top view this close to the table is a fold, m.
        field_of_view_half_extent_m: every vertex must satisfy ``|x| <= a`` and ``|y| <= b``, m.
        max_attempts: attempts before giving up.
        physics: the physics configuration used for the manipulations.
    """

    min_manipulations: int = 2
    max_manipulations: int = 4
    manipulations: tuple[str, ...] = MANIPULATIONS
    pinch_radius_m: float = 0.02
    settle_s: float = 0.3
    final_settle_s: float = 1.0
    max_flatness: float = 0.85
    min_flatness: float = 0.5
    fold_height_m: float = 0.002
    field_of_view_half_extent_m: tuple[float, float] = (0.6, 0.45)
    max_attempts: int = 20
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)

    def __post_init__(self) -> None:
        if not 1 <= self.min_manipulations <= self.max_manipulations:
            raise ValueError(
                "manipulation counts must satisfy 1 <= min_manipulations <= max_manipulations, "
                f"got {self.min_manipulations}, {self.max_manipulations}"
            )
        unknown = sorted(set(self.manipulations) - set(MANIPULATIONS))
        if not self.manipulations or unknown:
            raise ValueError(
                f"manipulations must be a non-empty subset of {MANIPULATIONS}, "
                f"got {self.manipulations}"
            )
        for name in ("pinch_radius_m", "final_settle_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.settle_s >= 0:
            raise ValueError(f"settle_s must be >= 0, got {self.settle_s}")
        if not 0 <= self.min_flatness < self.max_flatness < 1:
            raise ValueError(
                "flatness bounds must satisfy 0 <= min_flatness < max_flatness < 1, "
                f"got {self.min_flatness}, {self.max_flatness}"
            )
        if not self.fold_height_m > 0:
            raise ValueError(f"fold_height_m must be > 0, got {self.fold_height_m}")
        extent = np.asarray(self.field_of_view_half_extent_m, dtype=float)
        if extent.shape != (2,) or not np.all(extent > 0):
            raise ValueError(
                f"field_of_view_half_extent_m must be two positive numbers, got {extent}"
            )
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")


def random_wrinkled_state(
    template: PanelGeometry,
    material: FabricMaterial,
    seed: int | np.random.Generator = 0,
    x: float = 0.0,
    y: float = 0.0,
    neckline_deg: float = 0.0,
    config: InitialStateConfig | None = None,
) -> np.ndarray:
    """A random wrinkled panel at rest with its centroid at ``(x, y)``.

    Args:
        template: the panel's template mesh.
        material: fabric parameters.
        seed: an integer seed or a generator to draw from.
        x: centroid x in Σw, m.
        y: centroid y in Σw, m.
        neckline_deg: neckline orientation (yaw of the panel), degrees; the method's protocol
            uses 0, 90, 180 and 270.
        config: generator parameters.

    Returns:
        (N, 3) vertex positions in the template's order.

    Raises:
        ValueError: the flat panel at that pose does not fit the field of view.
        RuntimeError: no acceptable state within ``max_attempts``.
    """
    config = config or InitialStateConfig()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    yaw = np.radians(neckline_deg)
    flat = _placed(template.vertices, x, y, yaw)
    if not _in_view(flat, config):
        half_x, half_y = config.field_of_view_half_extent_m
        raise ValueError(
            f"the flat panel at x={x}, y={y}, neckline {neckline_deg} deg leaves the field of view "
            f"|x| <= {half_x}, |y| <= {half_y}"
        )
    physics = FabricTablePhysics(template, material, config.physics, seed=int(rng.integers(2**31)))
    for _ in range(config.max_attempts):
        physics.reset(flat)
        count = int(rng.integers(config.min_manipulations, config.max_manipulations + 1))
        for _ in range(count):
            kind = config.manipulations[int(rng.integers(len(config.manipulations)))]
            _MANIPULATE[kind](physics, rng, config)
            physics.release()
            physics.step(config.settle_s)
        physics.step(config.final_settle_s)
        state = _aligned(physics.vertices, template.vertices, x, y, yaw)
        if (
            config.min_flatness <= _flatness(state) <= config.max_flatness
            and not _folded(state, template.faces, config.fold_height_m)
            and _in_view(state, config)
        ):
            return state
    raise RuntimeError(
        f"no acceptable wrinkled state in {config.max_attempts} attempts (wrinkled enough, "
        "unfolded and inside the field of view); loosen InitialStateConfig"
    )


def _placed(vertices: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    placed = np.array(vertices, dtype=float)
    placed[:, :2] = vertices[:, :2] @ np.array([[c, s], [-s, c]]) + (x, y)
    return placed


def _aligned(state: np.ndarray, rest: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """Move ``state`` rigidly in the plane onto the pose ``(x, y, yaw)`` of the flat panel."""
    target = _placed(rest, 0.0, 0.0, yaw)[:, :2]
    centred = state[:, :2] - state[:, :2].mean(axis=0)
    target = target - target.mean(axis=0)
    cross = np.sum(centred[:, 0] * target[:, 1] - centred[:, 1] * target[:, 0])
    dot = np.sum(centred * target)
    angle = np.arctan2(cross, dot)  # rotation taking the state onto the target orientation
    c, s = np.cos(angle), np.sin(angle)
    aligned = state.copy()
    aligned[:, :2] = centred @ np.array([[c, s], [-s, c]]) + (x, y)
    return aligned


def _flatness(vertices: np.ndarray) -> float:
    return float(np.mean(np.abs(vertices[:, 2]) <= FLATNESS_TOLERANCE_M))


def _folded(vertices: np.ndarray, faces: np.ndarray, fold_height: float) -> bool:
    """Whether a triangle flipped in the top view lies near the table (a layer over a layer)."""
    a, b, c = (vertices[faces[:, k], :2] for k in range(3))
    signed = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    low = vertices[faces, 2].mean(axis=1) < fold_height
    return bool(np.any((signed <= 0) & low))


def _in_view(vertices: np.ndarray, config: InitialStateConfig) -> bool:
    half_x, half_y = config.field_of_view_half_extent_m
    return bool(
        np.all(np.abs(vertices[:, 0]) <= half_x) and np.all(np.abs(vertices[:, 1]) <= half_y)
    )


def _patch(physics: FabricTablePhysics, centre: int, radius: float) -> np.ndarray:
    x = physics.vertices
    return np.flatnonzero(np.linalg.norm(x[:, :2] - x[centre, :2], axis=1) <= radius)


def _move(physics: FabricTablePhysics, indices: np.ndarray, offset: np.ndarray, duration: float):
    physics.pin(indices, physics.vertices[indices] + offset)
    physics.step(duration)


def _two_patches(physics: FabricTablePhysics, rng: np.random.Generator, config: InitialStateConfig):
    """Two pinched patches 0.15–0.35 m apart, and the unit vector from the first to the second."""
    x = physics.vertices
    n = len(x)
    for _ in range(50):
        i, j = (int(k) for k in rng.integers(n, size=2))
        gap = x[j, :2] - x[i, :2]
        distance = float(np.linalg.norm(gap))
        if 0.15 <= distance <= 0.35:
            break
    a = _patch(physics, i, config.pinch_radius_m)
    b = _patch(physics, j, config.pinch_radius_m)
    return a, b[~np.isin(b, a)], gap / max(distance, 1e-9), distance


def _pinch_drag(physics: FabricTablePhysics, rng: np.random.Generator, config: InitialStateConfig):
    patch = _patch(physics, int(rng.integers(physics.model.n_vertices)), config.pinch_radius_m)
    lift = rng.uniform(0.01, 0.03)
    heading = rng.uniform(0.0, 2.0 * np.pi)
    drag = rng.uniform(0.05, 0.12) * np.array([np.cos(heading), np.sin(heading), 0.0])
    _move(physics, patch, np.array([0.0, 0.0, lift]), 0.2)
    _move(physics, patch, drag, rng.uniform(0.4, 0.8))
    _move(physics, patch, np.array([0.0, 0.0, -0.8 * lift]), 0.2)


def _compress(physics: FabricTablePhysics, rng: np.random.Generator, config: InitialStateConfig):
    a, b, unit, distance = _two_patches(physics, rng, config)
    squeeze = rng.uniform(0.15, 0.35) * distance / 2.0
    step = np.array([unit[0], unit[1], 0.0]) * squeeze
    duration = rng.uniform(0.5, 1.0)
    physics.pin(a, physics.vertices[a] + step)
    physics.pin(b, physics.vertices[b] - step)
    physics.step(duration)


def _shear(physics: FabricTablePhysics, rng: np.random.Generator, config: InitialStateConfig):
    a, b, unit, _ = _two_patches(physics, rng, config)
    across = np.array([-unit[1], unit[0], 0.0]) * rng.uniform(0.03, 0.08)
    duration = rng.uniform(0.5, 1.0)
    physics.pin(a, physics.vertices[a] + across)
    physics.pin(b, physics.vertices[b] - across)
    physics.step(duration)


def _lift_drop(physics: FabricTablePhysics, rng: np.random.Generator, config: InitialStateConfig):
    patch = _patch(physics, int(rng.integers(physics.model.n_vertices)), config.pinch_radius_m)
    heading = rng.uniform(0.0, 2.0 * np.pi)
    shift = rng.uniform(0.0, 0.08) * np.array([np.cos(heading), np.sin(heading), 0.0])
    _move(
        physics, patch, np.array([0.0, 0.0, rng.uniform(0.08, 0.18)]) + shift, rng.uniform(0.4, 0.7)
    )


_MANIPULATE = {
    "pinch_drag": _pinch_drag,
    "compress": _compress,
    "shear": _shear,
    "lift_drop": _lift_drop,
}
