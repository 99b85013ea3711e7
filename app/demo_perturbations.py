"""Online perturbations of a demonstration (section V-A): re-wrinkling and displaced grasps.

The method's demonstrations were made robust by two perturbations while the operator worked:
flattened regions of the fabric were re-wrinkled, and the grasps were displaced from the correct
point. In simulation:

* **re-wrinkling** (:class:`Rewrinkler`): once the panel is flat again (the true ``Φ`` at least
  ``trigger_flatness``), two patches of a flat region clear of both pads are slid towards each
  other (:class:`hardware.sim.manipulations.PatchSqueeze`), so the fabric between them buckles
  while the demonstrator goes on; an episode gets each of ``max_count`` re-wrinkles with
  probability ``probability``; in a teleoperated demonstration the operator can also ask for
  one at any time (:meth:`Rewrinkler.request`), which needs a flat region but not the
  schedule;
* **displaced grasps**: the expert's own ``grasp_displacement``
  (:class:`control.policies.expert.GraspDisplacementConfig`), with this config's probability and
  distances and a seed of the episode.

Both are privileged simulator actions; they live here, in the application, and never reach
perception or control, which see only their effect on the panel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hardware.sim.manipulations import PatchSqueeze, check_range
from hardware.sim.world import SimWorld
from perception.metrics import flatness


@dataclass(frozen=True)
class RewrinkleConfig:
    """Re-wrinkling a flattened region during an episode.

    Attributes:
        probability: chance of each of the ``max_count`` re-wrinkles of an episode, in [0, 1].
        max_count: the most re-wrinkles of one episode.
        trigger_flatness: a re-wrinkle waits until the true flatness ``Φ`` reaches this (the
            panel has been flattened); below the handoff's 0.95, so it comes before the episode
            could end.
        earliest_s: no re-wrinkle before this sim time, s.
        min_interval_s: time from the end of one re-wrinkle to the start of the next, s.
        gap_m: (min, max) distance between the two patches' centres, m.
        squeeze_fraction: (min, max) fraction of half the gap each patch travels.
        duration_s: (min, max) duration of the squeeze, s.
        patch_radius_m: radius of each patch, m.
        pad_clearance_m: patch centres keep this far from both pads' centres, m.
        height_tolerance_m: a vertex this close to the table counts as flat, m.
    """

    probability: float = 0.5
    max_count: int = 2
    trigger_flatness: float = 0.9
    earliest_s: float = 3.0
    min_interval_s: float = 5.0
    gap_m: tuple[float, float] = (0.12, 0.25)
    squeeze_fraction: tuple[float, float] = (0.15, 0.35)
    duration_s: tuple[float, float] = (0.5, 1.0)
    patch_radius_m: float = 0.02
    pad_clearance_m: float = 0.06
    height_tolerance_m: float = 0.005

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"probability must lie in [0, 1], got {self.probability}")
        if isinstance(self.max_count, bool) or self.max_count < 0:
            raise ValueError(f"max_count must be an integer >= 0, got {self.max_count!r}")
        if not 0.0 < self.trigger_flatness <= 1.0:
            raise ValueError(f"trigger_flatness must lie in (0, 1], got {self.trigger_flatness}")
        for name in ("earliest_s", "min_interval_s", "pad_clearance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        for name in ("patch_radius_m", "height_tolerance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        for name in ("gap_m", "squeeze_fraction", "duration_s"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
            check_range(getattr(self, name), name)
        if self.squeeze_fraction[1] >= 1.0:
            raise ValueError(f"squeeze_fraction must stay below 1, got {self.squeeze_fraction}")


@dataclass(frozen=True)
class PerturbationConfig:
    """The online perturbations of every demonstration.

    Attributes:
        rewrinkle: re-wrinkling flattened regions.
        grasp_probability: chance that a primitive's grasp is displaced, in [0, 1].
        grasp_distance_m: (min, max) length of a displacement, m.
    """

    rewrinkle: RewrinkleConfig = field(default_factory=RewrinkleConfig)
    grasp_probability: float = 0.2
    grasp_distance_m: tuple[float, float] = (0.01, 0.03)

    def __post_init__(self) -> None:
        if not 0.0 <= self.grasp_probability <= 1.0:
            raise ValueError(f"grasp_probability must lie in [0, 1], got {self.grasp_probability}")
        object.__setattr__(self, "grasp_distance_m", tuple(float(v) for v in self.grasp_distance_m))
        check_range(self.grasp_distance_m, "grasp_distance_m", strict=False)


class Rewrinkler:
    """Re-wrinkles flattened regions of one episode's panel (see the module).

    Call :meth:`tick` once per control period, after the tree's tick and before the world steps.
    Every draw comes from ``rng`` in a fixed order, so an episode's re-wrinkles are a pure
    function of its seed and its trajectory (and, teleoperated, of the operator's requests).
    Each applied re-wrinkle is listed in :attr:`applied` with its ``trigger``: ``scheduled``
    or ``operator``; a request that finds no flat region clear of the pads is counted in
    :attr:`declined`.

    Args:
        config: when and how.
        world: the episode's simulated world.
        rng: the episode's re-wrinkling generator.
    """

    def __init__(self, config: RewrinkleConfig, world: SimWorld, rng: np.random.Generator) -> None:
        self.config = config
        self.world = world
        self.rng = rng
        self.planned = int(np.sum(rng.uniform(size=config.max_count) < config.probability))
        self.applied: list[dict] = []
        self.declined = 0
        self._scheduled = 0
        self._requested = False
        self._squeeze: PatchSqueeze | None = None
        self._ready_at = config.earliest_s

    @property
    def busy(self) -> bool:
        """Whether a re-wrinkle is under way or still to come (scheduled or requested)."""
        return self._squeeze is not None or self._scheduled < self.planned or self._requested

    def request(self) -> None:
        """Re-wrinkle at the next tick that is not busy with a squeeze, whatever the schedule."""
        self._requested = True

    def tick(self, now: float) -> None:
        """Go on with the squeeze under way, or start the next one when it is due."""
        if self._squeeze is not None:
            self._squeeze.advance()
            if not self._squeeze.active:
                self._squeeze = None
                self._ready_at = now + self.config.min_interval_s
            return
        if self._requested:
            self._requested = False
            vertices = self.world.truth.vertices()
            phi = flatness(vertices, self.config.height_tolerance_m)
            if not self._begin(vertices, now, phi, "operator"):
                self.declined += 1
            return
        if self._scheduled >= self.planned or now < self._ready_at - 1e-9:
            return
        vertices = self.world.truth.vertices()
        phi = flatness(vertices, self.config.height_tolerance_m)
        if phi < self.config.trigger_flatness:
            return
        if self._begin(vertices, now, phi, "scheduled"):
            self._scheduled += 1

    def _begin(self, vertices: np.ndarray, now: float, phi: float, trigger: str) -> bool:
        """Start a squeeze now; whether the panel had a region for one."""
        squeeze = self._start(vertices, now, phi, trigger)
        if squeeze is None:
            return False
        self._squeeze = squeeze
        squeeze.advance()
        return True

    def _start(
        self, vertices: np.ndarray, now: float, phi: float, trigger: str
    ) -> PatchSqueeze | None:
        """A squeeze of two flat patches clear of the pads, or None where the panel has none."""
        cfg = self.config
        xy = vertices[:, :2]
        pads = self.world.truth.pad_poses()[:, :2]
        clear = np.min(np.linalg.norm(xy[:, None, :] - pads[None], axis=2), axis=1)
        usable = np.flatnonzero(
            (np.abs(vertices[:, 2]) <= cfg.height_tolerance_m)
            & ~self.world.template.is_boundary
            & (clear >= cfg.pad_clearance_m)
        )
        if len(usable) < 2:
            return None
        first = int(usable[int(self.rng.integers(len(usable)))])
        gaps = np.linalg.norm(xy[usable] - xy[first], axis=1)
        partners = usable[(gaps >= cfg.gap_m[0]) & (gaps <= cfg.gap_m[1])]
        if len(partners) == 0:
            return None
        second = int(partners[int(self.rng.integers(len(partners)))])
        gap = float(np.linalg.norm(xy[second] - xy[first]))
        squeeze_m = float(self.rng.uniform(*cfg.squeeze_fraction)) * gap / 2.0
        duration = float(self.rng.uniform(*cfg.duration_s))
        squeeze = PatchSqueeze(self.world, first, second, squeeze_m, duration, cfg.patch_radius_m)
        self.applied.append(
            {
                "trigger": trigger,
                "time_s": round(now, 6),
                "flatness_before": phi,
                "centres_xy_m": [xy[first].tolist(), xy[second].tolist()],
                "vertices": [first, second],
                "gap_m": gap,
                "squeeze_m": squeeze_m,
                "duration_s": squeeze.steps * self.world.control_period_s,
            }
        )
        return squeeze
