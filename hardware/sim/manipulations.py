"""Randomised manipulations of a :class:`~hardware.sim.world.SimWorld`'s panel.

The synthetic data of the mesh predictor shows the panel in the states a robot puts it in; these
are the manipulations that make them, on top of those of :mod:`hardware.sim.initial_states`:

* :func:`random_pad_poses`: where the pads are when a frame is taken, each over the fabric
  (resting on it or hovering above it) or at home, so that pads and arms hide the view as on
  the robot; :func:`pad_resting_height` is the height a pad rests at on the fabric;
* :func:`lift_two_patches` (``two_hand_lift``): two pinched patches lifted, moved together or
  towards each other, lowered and released (privileged pins, as in the initial states);
* :func:`drag_with_pads` (``pad_drag``, ``two_pad_drag``): one or both pads press on the fabric
  and drag it through the :class:`~hardware.interfaces.DualArm` interface, as on the robot, then
  lift off or keep pressing;
* :class:`PatchSqueeze`: two pinched patches slid towards each other while the world runs, one
  control period at a time, so the panel buckles between them mid-episode (the demonstrations'
  re-wrinkling of a flattened region).

Each draws from the generator it is given, in a fixed order, so a seed gives the same state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hardware.interfaces import ArmCommand, DualArmCommand
from hardware.sim.world import SimWorld

TWO_PAD_MODES = ("together", "towards", "apart", "shear")
"""How the two pads of ``two_pad_drag`` move: the same way, towards or away from each other, or
in opposite directions across their join."""


class ManipulationError(RuntimeError):
    """A manipulation that cannot be made on this state (no patch at the requested distance)."""


def check_range(
    value: tuple[float, float], name: str, low: float = 0.0, strict: bool = True
) -> None:
    """Refuse a ``(min, max)`` range with ``min > max`` or ``min`` not above ``low``.

    Args:
        value: the range.
        name: its name in the message.
        low: the bound ``min`` must exceed (or reach, with ``strict=False``).
        strict: whether ``min`` must be strictly above ``low``.

    Raises:
        ValueError: names the range and the broken constraint.
    """
    ok = len(value) == 2 and value[0] <= value[1]
    ok = ok and (value[0] > low if strict else value[0] >= low)
    if not ok:
        relation = ">" if strict else ">="
        raise ValueError(f"{name} must be (min, max) with min <= max and min {relation} {low}")


@dataclass(frozen=True)
class PadDragConfig:
    """The robot-pad manipulations ``pad_drag`` and ``two_pad_drag`` (:func:`drag_with_pads`).

    Attributes:
        press_force_n: range of the pressing force ``F_z^d``, N.
        speed_m_s: range of the planar drag speed of each pad, m/s.
        press_s: time the pads press before they move, s.
        drag_s: range of the drag duration, s.
        pad_distance_m: range of the distance between the two pads of ``two_pad_drag``, m.
        release_probability: probability that the pads lift off after the drag (else the
            sample shows them pressing, mid-manipulation).
        release_s: time from lift-off to the saved state, s.
    """

    press_force_n: tuple[float, float] = (2.0, 8.0)
    speed_m_s: tuple[float, float] = (0.02, 0.08)
    press_s: float = 0.3
    drag_s: tuple[float, float] = (0.4, 1.5)
    pad_distance_m: tuple[float, float] = (0.1, 0.3)
    release_probability: float = 0.5
    release_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("press_force_n", "speed_m_s", "drag_s", "pad_distance_m"):
            check_range(getattr(self, name), name)
        if self.press_s <= 0.0 or self.release_s <= 0.0:
            raise ValueError(
                f"press_s and release_s must be > 0, got {self.press_s}, {self.release_s}"
            )
        if not 0.0 <= self.release_probability <= 1.0:
            raise ValueError(
                f"release_probability must be a probability, got {self.release_probability}"
            )


@dataclass(frozen=True)
class TwoHandLiftConfig:
    """The manipulation ``two_hand_lift``: two pinched patches lifted, moved and lowered.

    Attributes:
        gap_m: range of the distance between the two patches, m.
        lift_m: range of the lift height, m.
        move_m: range of the distance each patch travels in the air, m.
        move_s: range of the duration of that motion, s.
        settle_s: free settling time after the release, s.
    """

    gap_m: tuple[float, float] = (0.15, 0.35)
    lift_m: tuple[float, float] = (0.02, 0.08)
    move_m: tuple[float, float] = (0.0, 0.1)
    move_s: tuple[float, float] = (0.4, 0.8)
    settle_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("gap_m", "lift_m", "move_s"):
            check_range(getattr(self, name), name)
        check_range(self.move_m, "move_m", strict=False)
        if self.settle_s < 0.0:
            raise ValueError(f"settle_s must be >= 0, got {self.settle_s}")


def pad_resting_height(world: SimWorld, vertices: np.ndarray, centre: np.ndarray) -> float:
    """Height of a pad's bottom face resting on the fabric top around ``centre``.

    Args:
        world: the world (its pad radius and fabric thickness).
        vertices: (N, 3) the panel's mid-surface in Σw, metres.
        centre: the pad's centre; its x and y are used, metres.

    Returns:
        The highest vertex under the pad plus the fabric's thickness (the thickness alone where
        no vertex lies under it), metres.
    """
    radius = world.config.physics.pad_radius_m
    near = np.hypot(*(vertices[:, :2] - centre[:2]).T) <= radius
    top = vertices[near, 2].max() if near.any() else 0.0
    return float(top + world.config.material.thickness_m)


def random_pad_poses(
    world: SimWorld,
    vertices: np.ndarray,
    rng: np.random.Generator,
    over_fabric: float,
    pressing: float,
) -> np.ndarray:
    """Random pad poses: each over the fabric (resting on it or hovering) or at home.

    The world is not changed; pass the poses to :meth:`~hardware.sim.world.SimWorld.reset`.

    Args:
        world: the world (its pads' home and hover height, its panel's interior vertices).
        vertices: (N, 3) the panel in Σw, metres.
        rng: draws, per pad in turn, its yaw, whether it is over the fabric, over which interior
            vertex and whether it rests there.
        over_fabric: probability that a pad is placed over the fabric (else at home, hovering).
        pressing: probability that a pad over the fabric rests on it (else it hovers, at least at
            the hover height).

    Returns:
        (2, 4) ``(x, y, z, yaw)`` of the left and right pad (z: bottom face), metres and radians.
    """
    physics = world.config.physics
    interior = np.flatnonzero(~world.template.is_boundary)
    poses = np.zeros((2, 4))
    for side in range(2):
        poses[side, 3] = rng.uniform(-np.pi, np.pi)
        if rng.uniform() < over_fabric:
            centre = vertices[interior[int(rng.integers(len(interior)))]]
            poses[side, :3] = [centre[0], centre[1], pad_resting_height(world, vertices, centre)]
            if rng.uniform() >= pressing:
                poses[side, 2] = max(poses[side, 2], physics.hover_height_m)
        else:
            poses[side, :2] = physics.home_positions[side]
            poses[side, 2] = physics.hover_height_m
    return poses


def lift_two_patches(
    world: SimWorld, vertices: np.ndarray, config: TwoHandLiftConfig, rng: np.random.Generator
) -> np.ndarray:
    """Pinch two patches, lift them, move them together or towards each other, lower, release.

    The world is reset to ``vertices`` first. The patches are the vertices within the initial
    state's pinch radius of two interior vertices ``gap_m`` apart; they are pinned to kinematic
    targets (privileged, as in :mod:`hardware.sim.initial_states`), raised by a drawn lift,
    moved the same way or along their join towards each other, lowered by 80 % of the lift and
    released, and the panel settles for ``settle_s``.

    Args:
        world: the world whose physics is manipulated.
        vertices: (N, 3) the panel to start from, in Σw, metres.
        config: the ranges of the draws.
        rng: draws the patches, the motion, the lift and the duration, in that order.

    Returns:
        (N, 3) the settled panel.

    Raises:
        ManipulationError: no interior vertex lies at a distance within ``gap_m`` of the first.
    """
    physics = world.truth.physics
    world.reset(vertices)
    interior = np.flatnonzero(~world.template.is_boundary)
    first = interior[int(rng.integers(len(interior)))]
    gaps = np.linalg.norm(vertices[interior, :2] - vertices[first, :2], axis=1)
    candidates = interior[(gaps >= config.gap_m[0]) & (gaps <= config.gap_m[1])]
    if len(candidates) == 0:
        raise ManipulationError("no second patch at the requested distance")
    second = candidates[int(rng.integers(len(candidates)))]
    radius = world.config.initial_state.pinch_radius_m

    def patch(centre: int) -> np.ndarray:
        return np.flatnonzero(
            np.linalg.norm(vertices[:, :2] - vertices[centre, :2], axis=1) <= radius
        )

    a, b = patch(first), patch(second)
    b = b[~np.isin(b, a)]
    join = vertices[second, :2] - vertices[first, :2]
    join /= np.linalg.norm(join)
    distance = rng.uniform(*config.move_m)
    heading = rng.uniform(0.0, 2.0 * np.pi)
    together = np.array([np.cos(heading), np.sin(heading)]) * distance
    offsets = (together, together) if rng.uniform() < 0.5 else (join * distance, -join * distance)
    lift = rng.uniform(*config.lift_m)

    def move(shift_a: np.ndarray, shift_b: np.ndarray, seconds: float) -> None:
        x = physics.vertices
        physics.pin(np.concatenate([a, b]), np.vstack([x[a] + shift_a, x[b] + shift_b]))
        physics.step(seconds)

    up = np.array([0.0, 0.0, lift])
    move(up, up, 0.2)
    move(np.append(offsets[0], 0.0), np.append(offsets[1], 0.0), rng.uniform(*config.move_s))
    move(-0.8 * up, -0.8 * up, 0.2)
    physics.release()
    physics.step(config.settle_s)
    return physics.vertices


def drag_with_pads(
    world: SimWorld,
    vertices: np.ndarray,
    n_pads: int,
    config: PadDragConfig,
    rng: np.random.Generator,
) -> None:
    """Press ``n_pads`` pads on the fabric, drag, and lift them off or keep them pressing.

    The world is reset to ``vertices`` with the dragging pads resting on interior vertices (the
    second ``pad_distance_m`` from the first) and the others at home. The pads then press for
    ``press_s``, drag at a drawn speed for a drawn time (one pad in a drawn direction; two pads
    in one of :data:`TWO_PAD_MODES`) and, with probability ``release_probability``, lift off for
    ``release_s``. Everything goes through the world's :class:`~hardware.interfaces.DualArm`
    (which must be connected), one command per control period.

    Args:
        world: the world; its arms are commanded and its clock advances.
        vertices: (N, 3) the panel to start from, in Σw, metres.
        n_pads: 1 (``pad_drag``) or 2 (``two_pad_drag``).
        config: the ranges of the draws.
        rng: draws the grasp points, the pads' sides and yaws, the motion, the force, the drag
            time and the release, in that order.

    Raises:
        ManipulationError: two pads and no interior vertex within ``pad_distance_m`` of the
            first.
    """
    physics = world.config.physics
    interior = np.flatnonzero(~world.template.is_boundary)
    first = vertices[interior[int(rng.integers(len(interior)))], :2]
    centres = [first]
    if n_pads == 2:
        gaps = np.linalg.norm(vertices[interior, :2] - first, axis=1)
        low, high = config.pad_distance_m
        candidates = interior[(gaps >= low) & (gaps <= high)]
        if len(candidates) == 0:
            raise ManipulationError("no second grasp point at the requested distance")
        centres.append(vertices[candidates[int(rng.integers(len(candidates)))], :2])
    poses = np.zeros((2, 4))
    poses[:, :2] = physics.home_positions
    poses[:, 2] = physics.hover_height_m
    sides = rng.permutation(2)[:n_pads]
    for side, centre in zip(sides, centres, strict=True):
        poses[side, :3] = [*centre, pad_resting_height(world, vertices, np.asarray(centre))]
        poses[side, 3] = rng.uniform(-np.pi, np.pi)
    world.reset(vertices, pad_positions=poses)
    speed = rng.uniform(*config.speed_m_s)
    heading = rng.uniform(0.0, 2.0 * np.pi)
    direction = np.array([np.cos(heading), np.sin(heading)])
    velocities = np.zeros((2, 2))
    velocities[sides[0]] = speed * direction
    if n_pads == 2:
        mode = TWO_PAD_MODES[int(rng.integers(len(TWO_PAD_MODES)))]
        join = (centres[1] - centres[0]) / np.linalg.norm(centres[1] - centres[0])
        across = np.array([-join[1], join[0]])
        first_velocity, second_velocity = {
            "together": (direction, direction),
            "towards": (join, -join),
            "apart": (-join, join),
            "shear": (across, -across),
        }[mode]
        velocities[sides[0]] = speed * first_velocity
        velocities[sides[1]] = speed * second_velocity
    force = rng.uniform(*config.press_force_n)
    forces = np.zeros(2)
    forces[sides] = force
    period = world.control_period_s

    def run(seconds: float, moving: bool, pressing: bool) -> None:
        commands = [
            ArmCommand(
                *(velocities[side] if moving else (0.0, 0.0)),
                0.0,
                forces[side] if pressing else 0.0,
            )
            for side in range(2)
        ]
        for _ in range(max(1, round(seconds / period))):
            world.arms.send(DualArmCommand(*commands))
            world.step()

    run(config.press_s, moving=False, pressing=True)
    run(rng.uniform(*config.drag_s), moving=True, pressing=True)
    if rng.uniform() < config.release_probability:
        run(config.release_s, moving=False, pressing=False)


class PatchSqueeze:
    """Two patches slid towards each other while the world runs: a wrinkle made mid-episode.

    The patches are the vertices within ``radius_m`` of two vertices of the panel. Each call of
    :meth:`advance`, made once per control period before the world steps, pins both patches
    (privileged, as in :mod:`hardware.sim.initial_states`) to where they are to be at the end of
    that step, each moving ``squeeze_m`` along their join over ``duration_s`` in all, so the
    fabric between them buckles; the call after the last step releases them. Anything else
    (the pads, the policy) goes on acting meanwhile.

    Args:
        world: the world whose panel is squeezed.
        first: vertex index of the first patch's centre.
        second: vertex index of the second patch's centre.
        squeeze_m: distance each patch travels towards the other, m.
        duration_s: time the squeeze takes (whole control periods, at least one), s.
        radius_m: radius of each patch, m.

    Raises:
        ValueError: the two centres coincide, or ``squeeze_m`` is not in [0, half their distance).
    """

    def __init__(
        self,
        world: SimWorld,
        first: int,
        second: int,
        squeeze_m: float,
        duration_s: float,
        radius_m: float,
    ) -> None:
        self._physics = world.truth.physics
        x = self._physics.vertices
        join = x[second, :2] - x[first, :2]
        distance = float(np.linalg.norm(join))
        if not (distance > 0.0 and 0.0 <= squeeze_m < 0.5 * distance):
            raise ValueError(
                f"squeeze_m must lie in [0, half the patches' distance {distance:.3f} m), "
                f"got {squeeze_m}"
            )
        a = np.flatnonzero(np.linalg.norm(x[:, :2] - x[first, :2], axis=1) <= radius_m)
        b = np.flatnonzero(np.linalg.norm(x[:, :2] - x[second, :2], axis=1) <= radius_m)
        self._a, self._b = a, b[~np.isin(b, a)]
        self.steps = max(1, round(duration_s / world.control_period_s))
        self._step = np.append(join / distance, 0.0) * squeeze_m / self.steps
        self._done = 0

    @property
    def active(self) -> bool:
        """Whether the squeeze still has steps to make or patches to release."""
        return self._done <= self.steps

    def advance(self) -> None:
        """Pin the patches for the next control step, or release them after the last."""
        if not self.active:
            return
        if self._done == self.steps:
            self._physics.release(np.concatenate([self._a, self._b]))
        else:
            x = self._physics.vertices
            targets = np.vstack([x[self._a] + self._step, x[self._b] - self._step])
            self._physics.pin(np.concatenate([self._a, self._b]), targets)
        self._done += 1
