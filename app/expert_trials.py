"""The method's evaluation protocol for the scripted expert alone (issue 5's acceptance run).

Twenty episodes: the neckline at 0°, 90°, 180° and 270°, each with five random wrinkle seeds,
paired with twenty pre-sampled flat targets anywhere in the camera's field of view and at any
yaw. Each episode runs the loop the tree's coarse phase runs, at 20 Hz on the sim clock::

    arms -> oracle estimate -> expert.act -> DualArmController (with the grasp span) -> arms

and records when the handoff condition first holds on the true mesh (``Φ ≥ 0.95`` and
``‖ē‖ ≤ 0.05 m``), giving up after ``max_time_s`` of sim time. The expert sees only the
observation; the true mesh reaches it through the oracle estimator, as in the method's oracle
experiments.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from control.controller import DualArmController
from control.grasp_span import grasp_span
from control.impedance import ImpedanceController
from control.policies.base import CoarseObservation
from control.policies.expert import ExpertConfig, ScriptedExpert
from hardware.sim.initial_states import NECKLINE_ORIENTATIONS_DEG
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.estimator import OracleEstimator
from perception.metrics import flatness, mean_alignment_error_norm, planar_pose_error, target_mesh
from perception.template import TemplateMesh, default_template


@dataclass(frozen=True)
class TrialProtocol:
    """The episodes of the protocol and the handoff condition.

    Attributes:
        necklines_deg: neckline orientations of the initial states, degrees.
        wrinkle_seeds: seeds of the random wrinkled states, one episode per orientation and seed.
        target_seed: seed of the pre-sampled targets.
        field_of_view: (x, y) half extents of the camera's field of view on the table, m.
        target_margin_m: every target vertex keeps this distance inside the field of view, m.
        max_time_s: sim time an episode may take, s.
        flatness_threshold: handoff needs ``Φ`` at least this (``ε_Φ``).
        error_threshold: handoff needs ``‖ē‖`` at most this (``ε_ē``), m.
    """

    necklines_deg: tuple[float, ...] = NECKLINE_ORIENTATIONS_DEG
    wrinkle_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    target_seed: int = 0
    field_of_view: tuple[float, float] = (0.5, 0.4)
    target_margin_m: float = 0.05
    max_time_s: float = 90.0
    flatness_threshold: float = 0.95
    error_threshold: float = 0.05

    def __post_init__(self) -> None:
        if not self.necklines_deg or not self.wrinkle_seeds:
            raise ValueError("necklines_deg and wrinkle_seeds must both be non-empty")
        if len(self.field_of_view) != 2 or min(self.field_of_view) <= 0:
            raise ValueError(f"field_of_view must be two positive half extents, got {self}")
        for name in ("target_margin_m", "max_time_s", "error_threshold"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.flatness_threshold <= 1:
            raise ValueError(
                f"flatness_threshold must lie in (0, 1], got {self.flatness_threshold}"
            )


@dataclass(frozen=True)
class Episode:
    """One protocol episode.

    Attributes:
        index: position in the protocol, from 0.
        neckline_deg: neckline orientation of the initial state, degrees.
        wrinkle_seed: seed of the random wrinkled state.
        target: (x, y, yaw) of the flat target (m, m, rad).
    """

    index: int
    neckline_deg: float
    wrinkle_seed: int
    target: tuple[float, float, float]


@dataclass(frozen=True)
class TrialResult:
    """What one episode reached.

    Attributes:
        episode: the episode.
        initial_flatness: ``Φ`` of the initial state.
        initial_error: ``‖ē‖`` of the initial state, m.
        handoff_time: sim time at which the handoff condition first held, s (None: never).
        flatness: ``Φ`` at handoff (or at the time limit).
        error: ``‖ē‖`` at handoff (or at the time limit), m.
        angle_error: ``|θ|`` at handoff (or at the time limit), rad.
        primitives: labels of the primitives the expert started.
    """

    episode: Episode
    initial_flatness: float
    initial_error: float
    handoff_time: float | None
    flatness: float
    error: float
    angle_error: float
    primitives: tuple[str, ...] = field(default=())

    @property
    def success(self) -> bool:
        """Whether the handoff condition was reached in time."""
        return self.handoff_time is not None


def sample_targets(
    template: TemplateMesh,
    count: int,
    seed: int,
    field_of_view: tuple[float, float],
    margin: float,
) -> list[tuple[float, float, float]]:
    """Flat target poses ``(x, y, yaw)`` with the whole panel inside the field of view.

    The yaw is uniform on the circle; for it, x and y are uniform over the positions that keep
    every vertex at least ``margin`` inside ``|x| <= a``, ``|y| <= b``.

    Raises:
        ValueError: the panel at some yaw does not fit the field of view with the margin.
    """
    rng = np.random.default_rng(seed)
    half = np.asarray(field_of_view, dtype=float) - margin
    poses = []
    for _ in range(count):
        yaw = float(rng.uniform(-np.pi, np.pi))
        turned = target_mesh(template, 0.0, 0.0, yaw)[:, :2]
        low, high = -half - turned.min(axis=0), half - turned.max(axis=0)
        if np.any(low > high):
            raise ValueError(
                f"the panel at yaw {np.degrees(yaw):.0f} deg does not fit the field of view "
                f"±{field_of_view[0]} x ±{field_of_view[1]} m with a {margin} m margin"
            )
        x, y = rng.uniform(low, high)
        poses.append((float(x), float(y), yaw))
    return poses


def protocol_episodes(template: TemplateMesh, protocol: TrialProtocol) -> list[Episode]:
    """The protocol's episodes: every orientation × seed, each with its own pre-sampled target."""
    pairs = [(n, s) for n in protocol.necklines_deg for s in protocol.wrinkle_seeds]
    targets = sample_targets(
        template, len(pairs), protocol.target_seed, protocol.field_of_view, protocol.target_margin_m
    )
    return [
        Episode(i, float(n), int(s), target)
        for i, ((n, s), target) in enumerate(zip(pairs, targets, strict=True))
    ]


def handoff_reached(vertices: np.ndarray, target: np.ndarray, protocol: TrialProtocol) -> bool:
    """Whether the panel is flat and roughly aligned enough for the tree's handoff."""
    return (
        flatness(vertices) >= protocol.flatness_threshold
        and mean_alignment_error_norm(vertices, target) <= protocol.error_threshold
    )


def run_trial(
    world: SimWorld,
    episode: Episode,
    protocol: TrialProtocol,
    expert: ScriptedExpert,
    controller: DualArmController | None = None,
) -> TrialResult:
    """Run one episode: reset the world, then expert → controller → world until handoff.

    Args:
        world: the simulated cell (its template is the expert's).
        episode: which initial state and target.
        protocol: time limit and handoff condition.
        expert: the policy under test (reset here).
        controller: the dual-arm controller (a fresh one by default).
    """
    template = world.template
    target = target_mesh(template, *episode.target)
    world.reset(seed=episode.wrinkle_seed, neckline_deg=episode.neckline_deg, position=(0.0, 0.0))
    world.arms.connect()
    estimator = OracleEstimator(world.truth.vertices, target)
    controller = controller or DualArmController()
    controller.reset()
    expert.reset()
    start = world.truth.vertices()
    initial_flatness = flatness(start)
    initial_error = mean_alignment_error_norm(start, target)
    primitives: list[str] = []
    estimate = None
    handoff_time = None
    while True:
        truth = world.truth.vertices()
        if handoff_reached(truth, target, protocol):
            handoff_time = world.time
            break
        if world.time >= protocol.max_time_s - 1e-9:
            break
        state = world.arms.read()
        estimate = estimator.estimate(None, state, world.time) or estimate
        observation = CoarseObservation(target, estimate, None, state, world.time)
        script = expert.script
        action = expert.act(observation)
        if expert.script is not None and expert.script is not script:
            primitives.append(f"{world.time:.1f}s {expert.script.label}")
        pads = np.array([state.left.position[:2], state.right.position[:2]])
        span = grasp_span(template, estimate.vertices, pads)
        step = controller.step(action, state, grasp_span=span)
        world.arms.send(step.command)
        world.step()
    truth = world.truth.vertices()
    return TrialResult(
        episode=episode,
        initial_flatness=initial_flatness,
        initial_error=initial_error,
        handoff_time=handoff_time,
        flatness=flatness(truth),
        error=mean_alignment_error_norm(truth, target),
        angle_error=abs(planar_pose_error(truth, target).theta),
        primitives=tuple(primitives),
    )


def run_protocol(
    template: TemplateMesh,
    protocol: TrialProtocol | None = None,
    only: list[int] | None = None,
    expert_config: ExpertConfig | None = None,
    world_config: SimWorldConfig | None = None,
    progress: Callable[[TrialResult], None] | None = None,
) -> list[TrialResult]:
    """Run the protocol's episodes (or those listed in ``only``) with a fresh world.

    Args:
        template: the panel template.
        protocol: episodes and handoff condition.
        only: indices of the episodes to run (default: all).
        expert_config: the expert's configuration.
        world_config: the simulated cell's configuration.
        progress: called with each result as it finishes.
    """
    protocol = protocol or TrialProtocol()
    world = SimWorld(
        world_config or SimWorldConfig(),
        template,
        (ImpedanceController(), ImpedanceController()),
    )
    expert = ScriptedExpert(template, expert_config)
    results = []
    for episode in protocol_episodes(template, protocol):
        if only is not None and episode.index not in only:
            continue
        result = run_trial(world, episode, protocol, expert)
        results.append(result)
        if progress is not None:
            progress(result)
    return results


def format_row(result: TrialResult) -> str:
    """One table row."""
    e = result.episode
    x, y, yaw = e.target
    time = f"{result.handoff_time:6.1f}" if result.success else "    --"
    return (
        f"{e.index:>2}  {e.neckline_deg:>4.0f}  {e.wrinkle_seed:>4}  "
        f"{x:+.2f} {y:+.2f} {np.degrees(yaw):+5.0f}  "
        f"{result.initial_flatness:.2f} {100 * result.initial_error:5.1f}  {time}  "
        f"{result.flatness:.3f} {100 * result.error:5.1f} {np.degrees(result.angle_error):5.1f}  "
        f"{len(result.primitives):>3}"
    )


TABLE_HEADER = " #  neck  seed  target x,y,yaw(deg)  Φ0  ē0cm  handoff_s  Φ     ēcm   θdeg  prims"


def format_summary(results: list[TrialResult], protocol: TrialProtocol) -> str:
    """Success count and median time to handoff."""
    times = [r.handoff_time for r in results if r.handoff_time is not None]
    median = f"{statistics.median(times):.1f} s" if times else "--"
    return (
        f"handoff (Φ ≥ {protocol.flatness_threshold}, ‖ē‖ ≤ {protocol.error_threshold} m) within "
        f"{protocol.max_time_s:.0f} s: {len(times)}/{len(results)}; "
        f"median time to handoff {median}"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``rtff expert-trials`` options."""
    parser.add_argument(
        "--episodes",
        type=int,
        nargs="+",
        metavar="I",
        help="run only these protocol episodes, 0-19 (default: all)",
    )
    parser.add_argument(
        "--max-time", type=float, default=90.0, help="sim seconds per episode (default: 90)"
    )
    parser.add_argument(
        "--target-seed", type=int, default=0, help="seed of the pre-sampled targets (default: 0)"
    )
    parser.add_argument(
        "--primitives", action="store_true", help="list the primitives of failed episodes"
    )


def run(args: argparse.Namespace) -> int:
    """Run the protocol, printing a row per episode and the summary."""
    protocol = TrialProtocol(max_time_s=args.max_time, target_seed=args.target_seed)
    count = len(protocol.necklines_deg) * len(protocol.wrinkle_seeds)
    if args.episodes and not all(0 <= i < count for i in args.episodes):
        raise ValueError(f"--episodes must lie in 0..{count - 1}, got {args.episodes}")
    print(TABLE_HEADER, flush=True)

    def show(result: TrialResult) -> None:
        print(format_row(result), flush=True)
        if args.primitives and not result.success:
            for label in result.primitives:
                print(f"      {label}")

    results = run_protocol(default_template(), protocol, only=args.episodes, progress=show)
    print(format_summary(results, protocol))
    return 0
