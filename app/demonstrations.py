"""Demonstrations of the coarse phase as a LeRobot dataset (made by ``rtff collect-demos``).

MACT learns from demonstrations of the coarse phase (section V-A); in simulation the scripted
expert is the demonstrator. Each episode runs the real stack on the runtime loop
(:func:`app.runtime.run_targets`) with the tree in its coarse-only form (Safety ▸ Done after the
time limit ▸ CoarsePhase, as :func:`app.evaluation.expert_trials.coarse_only` builds it) and the
learned estimator by default (``run.estimator``; the oracle for comparison), because MACT must be
trained on the estimate it sees at run time, not on the simulator's truth. A thin wrapper around
the coarse policy (:class:`RecordingPolicy`) stores a frame each time the tree's coarse leaf
acts, once per 20 Hz tick: the observation from the leaf's own
:class:`~control.policies.base.CoarseObservation` through
:func:`~control.policies.mact.observation.observation_arrays` (features:
:mod:`control.policies.mact.features`; ``D^SEG`` through the learned estimator's segmenter) and
the action the expert returned. An episode ends when the handoff condition (the tree's enter
thresholds of ``Φ`` and ``‖ē‖``) holds on the true mesh, recorded as success, or at
``timeout_s`` of sim time.

Episode ``i`` is a pure function of ``(seed, i)`` (:func:`plan_episode`): a material (the run's
fabric, or one of ``materials``), the neckline rotated uniformly on [0°, 360°) before the
wrinkles are made, a random translation of the start within ``start_range_m`` (the flat panel
inside the camera's view), a wrinkle seed, a random target in view (:func:`app.task.
sample_target`) and the seeds of the online perturbations (:mod:`app.demo_perturbations`).

Teleoperation. With ``teleop`` set (``rtff collect-demos --teleop keyboard|spacemouse``) an
operator demonstrates instead of the expert: the same episodes (plan, tree, estimator, frames
and features), with the cell on the wall clock and the operator's command as the coarse
policy's action (:class:`app.teleop.Operator`). The scheduled re-wrinkles apply as for the
expert, and the operator can ask for one at any time (``r``); each is listed with its trigger.
The operator ends an episode as a success (``enter``) or a failure (``backspace``); it also ends
at the handoff condition (a success) and at ``timeout_s``. ``esc`` ends the collection: the
episode in progress is dropped and those before it are written, so a later run goes on from
there. Displaced grasps are the expert's perturbation; an operator's grasps are their own.

Storage. Episodes are made in ``workers`` processes and staged in the parent, in episode order,
as one compressed ``.npz`` each under ``OUT/.staging/`` (written atomically; a staged episode
is never made again). When every episode is staged they are written to the LeRobot dataset in
``OUT`` in one session (``LeRobotDataset.create``, or the existing dataset reopened, as
``lerobot-record --resume`` does), finalised, and the staged files removed; so the dataset is the
same for any ``workers``, an interrupted run resumes after the last staged episode, and a larger
``episodes`` extends a finished dataset. ``OUT/meta/rtff_config.json`` holds the resolved
config; ``OUT/meta/rtff_episodes.jsonl`` one line per episode (index, seed, material, start,
target, demonstrator, camera model, perturbations, success, handoff time, frames). A resume
with other settings is refused.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from app.assembly import assemble
from app.config import RunConfig, TargetConfig
from app.demo_perturbations import PerturbationConfig, Rewrinkler
from app.evaluation.expert_trials import handoff_reached
from app.executors import ExecutorConfig, LocalExecutorConfig, RayExecutorConfig
from app.runtime import ControlTime, WallClock, run_targets
from app.task import TargetPose, fits_in_view, sample_target
from app.teleop import Operator, TeleopConfig, lift_pads, teleop_run_config
from control.policies.base import CoarseObservation, CoarsePolicy
from control.policies.expert import ExpertConfig, GraspDisplacementConfig
from control.policies.mact.features import ACTION, DepthEncoding, dataset_features
from control.policies.mact.observation import action_array, observation_arrays
from hardware.interfaces import DualArmCommand, RgbdFrame
from hardware.sim.cell import SimCellConfig
from hardware.sim.materials import load_material
from hardware.teleop.device import TeleopDevice, TeleopEvent
from perception.estimator import EstimatorConfig
from perception.metrics import flatness, mean_alignment_error_norm
from perception.segmentation import GeometricSegmenter, GeometricSegmenterConfig
from perception.template import TemplateMesh

STAGING = ".staging"
CONFIG_FILE = "meta/rtff_config.json"
EPISODES_FILE = "meta/rtff_episodes.jsonl"
ROBOT_TYPE = "rtff_sim_dual_arm"
_START_DRAWS = 100
_UNCHECKED = ("episodes", "workers")
"""Keys a resume may change: how many episodes, and how many processes make them."""


@dataclass(frozen=True)
class DemoCollectionConfig:
    """What ``rtff collect-demos`` records.

    Attributes:
        run: the run every episode is built from (cell, panel, estimator, expert, tree,
            controller); its task, recording and visual servoing are set per episode.
        episodes: number of episodes.
        seed: seed of the collection; episode ``i`` depends on ``(seed, i)`` only.
        workers: worker processes.
        timeout_s: sim time an episode may take, s.
        materials: presets or YAML files an episode's fabric is drawn from; empty: the run's.
        start_range_m: the start's centroid is uniform in ``[-a, a] x [-b, b]``, m.
        depth: how depth images are stored.
        perturbations: the online perturbations.
        repo_id: the dataset's LeRobot repo id (stored locally, never pushed).
        teleop: the operator's device and mapping of teleoperated demonstrations (see the
            module); None: the scripted expert demonstrates.
        task: the frames' language task.
    """

    run: RunConfig = field(default_factory=RunConfig)
    episodes: int = 50
    seed: int = 0
    workers: int = 1
    timeout_s: float = 90.0
    materials: tuple[str, ...] = ()
    start_range_m: tuple[float, float] = (0.1, 0.08)
    depth: DepthEncoding = field(default_factory=DepthEncoding)
    perturbations: PerturbationConfig = field(default_factory=PerturbationConfig)
    repo_id: str = "local/rtff_demos"
    task: str = "flatten the panel onto the target pose"
    teleop: TeleopConfig | None = None

    def __post_init__(self) -> None:
        for name in ("episodes", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"timeout_s must be finite and > 0, got {self.timeout_s}")
        if not isinstance(self.run.cell, SimCellConfig):
            raise ValueError("run.cell.type: demonstrations are collected in simulation (sim)")
        if self.teleop is not None:
            if self.workers != 1:
                raise ValueError(
                    f"workers: one operator demonstrates; must be 1, got {self.workers}"
                )
            self.teleop.check_within(self.run)
        if not isinstance(self.run.coarse, ExpertConfig):
            raise ValueError("run.coarse.type: the demonstrator is the scripted expert (expert)")
        object.__setattr__(self, "materials", tuple(str(m) for m in self.materials))
        for material in self.materials:
            try:
                load_material(material)
            except ValueError as error:
                raise ValueError(f"materials: {error}") from None
        start = tuple(float(v) for v in self.start_range_m)
        if len(start) != 2 or not all(math.isfinite(v) and v >= 0 for v in start):
            raise ValueError(f"start_range_m must be two values >= 0, got {self.start_range_m}")
        object.__setattr__(self, "start_range_m", start)
        try:
            self.depth.shape(*self.depth_size)
        except ValueError as error:
            raise ValueError(f"depth.factor: {error}") from None
        owner, sep, name = self.repo_id.partition("/")
        if not (sep and owner and name) or "/" in name:
            raise ValueError(f"repo_id must be OWNER/NAME, got {self.repo_id!r}")

    @property
    def demonstrator(self) -> str:
        """``expert``, or ``teleop-<device>`` (an episode's ``demonstrator``)."""
        return "expert" if self.teleop is None else self.teleop.demonstrator

    @property
    def depth_size(self) -> tuple[int, int]:
        """The camera's ``(height, width)``."""
        camera = self.run.cell.camera
        return camera.height, camera.width


@dataclass(frozen=True)
class EpisodePlan:
    """Everything episode ``index`` draws from the collection's seed.

    Attributes:
        index: the episode's index.
        seed: the run's task seed (wrinkles, the cell's and estimator's noise).
        material: the fabric (preset name or YAML path).
        start: the start's centroid and neckline (``yaw_deg``: the neckline's orientation).
        target: the target pose.
        grasp_seed: seed of the displaced grasps.
        rewrinkle_seed: seed of the re-wrinkles.
    """

    index: int
    seed: int
    material: str
    start: TargetPose
    target: TargetPose
    grasp_seed: int
    rewrinkle_seed: int


def plan_episode(config: DemoCollectionConfig, template: TemplateMesh, index: int) -> EpisodePlan:
    """Episode ``index``'s draws (see the module); deterministic in ``(config.seed, index)``.

    Raises:
        ValueError: the flat panel fits the camera's view at none of the drawn starts.
    """
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, index]))
    run = config.run
    materials = config.materials or (run.cell.fabric,)
    material = materials[int(rng.integers(len(materials)))]
    neckline = float(rng.uniform(0.0, 360.0))
    a, b = config.start_range_m
    for _ in range(_START_DRAWS):
        start = TargetPose(float(rng.uniform(-a, a)), float(rng.uniform(-b, b)), neckline)
        if fits_in_view(template, start, run.view, run.task.target_margin_m):
            break
    else:
        raise ValueError(
            f"start_range_m: the flat panel at neckline {neckline:.0f}° fits the camera's view "
            f"at none of {_START_DRAWS} starts drawn within {config.start_range_m}"
        )
    seed, target_seed, grasp_seed, rewrinkle_seed = (int(s) for s in rng.integers(2**31, size=4))
    target = sample_target(template, target_seed, run.view, run.task.target_margin_m)
    return EpisodePlan(index, seed, material, start, target, grasp_seed, rewrinkle_seed)


def episode_config(config: DemoCollectionConfig, plan: EpisodePlan) -> RunConfig:
    """The run config of one episode: its fabric, start, target, displaced grasps, coarse only."""
    run = config.run
    perturbations = config.perturbations
    displacement = GraspDisplacementConfig(
        perturbations.grasp_probability, perturbations.grasp_distance_m, plan.grasp_seed
    )
    return replace(
        run,
        cell=replace(run.cell, fabric=plan.material),
        coarse=replace(run.coarse, grasp_displacement=displacement),
        tree=replace(run.tree, visual_servo=False, coarse_only_duration_s=config.timeout_s),
        task=replace(
            run.task,
            seed=plan.seed,
            orientation_deg=plan.start.yaw_deg,
            targets=[TargetConfig(*plan.target.as_tuple())],
            timeout_s=config.timeout_s,
        ),
        recording=replace(run.recording, path=None, viewer=None),
    )


class RecordingPolicy:
    """A coarse policy that records a frame of every action the policy it wraps returns.

    Implements :class:`~control.policies.base.CoarsePolicy`: the tree calls it as it would the
    wrapped policy, and each call appends the observation's arrays and the returned action.

    Args:
        policy: the demonstrator.
        encoding: how depth is stored.
        depth_size: the camera's ``(height, width)``.
        segmenter: masks the fabric for ``D^SEG``.
    """

    def __init__(
        self,
        policy: CoarsePolicy,
        encoding: DepthEncoding,
        depth_size: tuple[int, int],
        segmenter: GeometricSegmenter,
    ) -> None:
        self.policy = policy
        self.encoding = encoding
        self.depth_size = depth_size
        self.segmenter = segmenter
        self.frames: list[dict[str, np.ndarray]] = []
        self.times: list[float] = []
        self.camera: dict | None = None

    def reset(self) -> None:  # noqa: D102
        self.policy.reset()

    def act(self, observation: CoarseObservation) -> DualArmCommand:  # noqa: D102
        command = self.policy.act(observation)
        if self.camera is None and observation.frame is not None:
            self.camera = camera_description(observation.frame)
        arrays = observation_arrays(observation, self.encoding, self.depth_size, self.segmenter)
        arrays[ACTION] = action_array(command)
        self.frames.append(arrays)
        self.times.append(float(observation.time))
        return command


@dataclass
class Episode:
    """One recorded episode.

    Attributes:
        index: the episode's index.
        frames: each feature's (T, ...) float32 array, in time order.
        metadata: what made it and how it went (a line of ``rtff_episodes.jsonl``).
    """

    index: int
    frames: dict[str, np.ndarray]
    metadata: dict

    @property
    def length(self) -> int:
        """Frames in the episode."""
        return len(self.frames[ACTION])


def camera_description(frame: RgbdFrame) -> dict:
    """The camera model of a frame, as an episode's ``camera`` metadata holds it.

    Full-resolution pinhole intrinsics (pixels) and the (4, 4) camera-to-world pose, row by row:
    what a replay of the stored depth needs, whether the camera is simulated or calibrated.
    """
    k = frame.intrinsics
    return {
        "width": k.width,
        "height": k.height,
        "fx": k.fx,
        "fy": k.fy,
        "cx": k.cx,
        "cy": k.cy,
        "camera_to_world": np.asarray(frame.camera_to_world, dtype=float).tolist(),
    }


def _pose(pose: TargetPose) -> dict[str, float]:
    return {"x": pose.x, "y": pose.y, "yaw_deg": pose.yaw_deg}


def record_episode(
    config: DemoCollectionConfig,
    index: int,
    operator: Operator | None = None,
    wall_clock: WallClock | None = None,
    control_time: ControlTime | None = None,
) -> Episode | None:
    """Run and record episode ``index`` (deterministic for the expert; see the module).

    Args:
        config: the collection.
        index: the episode's index.
        operator: the operator of a teleoperated episode (its device connected); None: the
            scripted expert, in sim time.
        wall_clock: paces a teleoperated episode (default: one of the control period).
        control_time: the clock the operator's device reads, advanced once per tick.

    Returns:
        The episode; None when the operator ended the collection (``esc``) during it.

    Raises:
        RuntimeError: the coarse leaf never acted (no frame to record) in an expert episode.
        ValueError: a teleoperated episode ended before its first frame.
    """
    template = config.run.panel.load()
    plan = plan_episode(config, template, index)
    run_config = episode_config(config, plan)
    if operator is not None:
        run_config = teleop_run_config(run_config, config.timeout_s)
        operator.start()
    segmenter_config = GeometricSegmenterConfig().with_round_pads(
        run_config.cell.physics.pad_radius_m
    )

    def recorder(policy: CoarsePolicy) -> RecordingPolicy:
        demonstrator = policy if operator is None else operator.policy
        return RecordingPolicy(
            demonstrator, config.depth, config.depth_size, GeometricSegmenter(segmenter_config)
        )

    run = assemble(run_config, wrap_coarse=recorder)
    world = run.cell.world
    start = plan.start
    world.reset(seed=plan.seed, position=(start.x, start.y), neckline_deg=start.yaw_deg)
    truth, target = run.cell.observer, run.target_meshes[0]
    thresholds = run_config.tree.thresholds
    rewrinkler = Rewrinkler(
        config.perturbations.rewrinkle, world, np.random.default_rng(plan.rewrinkle_seed)
    )
    initial = truth.vertices()
    handoff: list[float] = []
    ended: list[str] = []
    ticks = [0]

    def operator_ends() -> bool:
        events = operator.poll()
        for event, reason in (
            (TeleopEvent.QUIT, "quit"),
            (TeleopEvent.SUCCESS, "operator: success"),
            (TeleopEvent.FAILURE, "operator: failure"),
        ):
            if event in events:
                ended.append(reason)
                return True
        if TeleopEvent.REWRINKLE in events:
            rewrinkler.request()
        return False

    def until() -> bool:
        if operator is not None and operator_ends():
            return True
        if rewrinkler.busy or not handoff_reached(truth.vertices(), target, thresholds):
            return False
        handoff.append(run.cell.now())
        return True

    def on_tick(_: int) -> None:
        ticks[0] += 1
        rewrinkler.tick(run.cell.now())
        if control_time is not None:
            control_time.advance()

    if operator is not None and wall_clock is None:
        wall_clock = WallClock(run_config.control_period_s)
    try:
        result = run_targets(
            run.cell,
            run.tree,
            run.target_meshes,
            run_config.control_period_s,
            config.timeout_s,
            on_tick=on_tick,
            clock=wall_clock,
            until=until,
        )
    finally:
        if operator is not None:
            lift_pads(
                run.cell,
                run.controller,
                run_config.tree.safety.lifted_force_n,
                run_config.control_period_s,
                wall_clock,
            )
        run.close()
    if ended == ["quit"]:
        return None
    recording: RecordingPolicy = run.coarse
    if not recording.frames:
        if operator is not None:
            raise ValueError(
                f"episode {index} ended before its first frame (the fabric estimate had not "
                "arrived): nothing to record; end an episode once the status shows the coarse "
                "phase acting"
            )
        raise RuntimeError(f"episode {index}: the coarse policy never acted")
    final = truth.vertices()
    fault = result.targets[0].fault
    if handoff:
        ended_by = "handoff"
    elif ended:
        ended_by = ended[0]
    else:
        ended_by = f"safety: {fault}" if fault else "timeout"
    frames = {
        key: np.stack([frame[key] for frame in recording.frames]) for key in recording.frames[0]
    }
    displacements = [dataclasses.asdict(d) for d in getattr(recording.policy, "displacements", ())]
    metadata = {
        "episode_index": index,
        "demonstrator": config.demonstrator,
        "seed": plan.seed,
        "material": plan.material,
        "estimator": EstimatorConfig.get_choice_name(type(run_config.estimator)),
        "start": {"x": start.x, "y": start.y, "neckline_deg": start.yaw_deg},
        "target": _pose(plan.target),
        "frames": len(recording.frames),
        "first_frame_time_s": recording.times[0],
        "camera": recording.camera,
        "ticks_without_frame": ticks[0] - len(recording.frames),
        "sim_time_s": run.cell.now(),
        "success": bool(handoff) or ended_by == "operator: success",
        "handoff_time_s": handoff[0] if handoff else None,
        "ended_by": ended_by,
        "initial_flatness": flatness(initial),
        "initial_error_m": mean_alignment_error_norm(initial, target),
        "final_flatness": flatness(final),
        "final_error_m": mean_alignment_error_norm(final, target),
        "perturbations": {
            "rewrinkles_planned": rewrinkler.planned,
            "rewrinkles": rewrinkler.applied,
            "grasp_displacements": displacements,
        },
    }
    if operator is not None:
        metadata["perturbations"]["rewrinkle_requests_declined"] = rewrinkler.declined
        metadata["timing"] = dataclasses.asdict(result.timing)
    return Episode(index, frames, metadata)


# ---------------------------------------------------------------------------- storage


def resolved(config: DemoCollectionConfig) -> dict:
    """The config as plain values, as ``rtff_config.json`` holds it."""
    from app.config_files import encode

    return encode(config)


def check_resume(stored: dict, config: DemoCollectionConfig, where: Path) -> None:
    """Refuse to go on with a collection whose stored config differs from ``config``.

    Raises:
        ValueError: one line naming the first key that differs (``episodes`` and ``workers``
            may change).
    """
    given = resolved(config)
    for key in _UNCHECKED:
        stored.pop(key, None)
        given.pop(key, None)
    difference = _first_difference(stored, given, "")
    if difference is not None:
        key, old, new = difference
        raise ValueError(
            f"{where} holds demonstrations collected with {key}={old!r}, not {new!r}; "
            "collect into another --out or run with the same settings"
        )


def _first_difference(old, new, path: str):
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new)):
            found = _first_difference(old.get(key), new.get(key), f"{path}.{key}" if path else key)
            if found is not None:
                return found
        return None
    return None if old == new else (path or "config", old, new)


def _staged_path(out: Path, index: int) -> Path:
    return out / STAGING / f"episode-{index:06d}.npz"


def stage(out: Path, episode: Episode) -> None:
    """Write ``episode`` to the staging folder, atomically."""
    path = _staged_path(out, episode.index)
    partial = path.with_name(path.stem + ".partial.npz")
    np.savez_compressed(
        partial, metadata=np.array(json.dumps(episode.metadata)), **_npz_keys(episode.frames)
    )
    os.replace(partial, path)


def _npz_keys(frames: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {key.replace(".", "__"): value for key, value in frames.items()}


def load_staged(out: Path, index: int) -> Episode:
    """A staged episode."""
    with np.load(_staged_path(out, index)) as data:
        metadata = json.loads(str(data["metadata"]))
        frames = {key.replace("__", "."): data[key] for key in data.files if key != "metadata"}
    return Episode(index, frames, metadata)


def dataset_episodes(out: Path) -> int:
    """Episodes in the LeRobot dataset at ``out`` (0 if there is none yet).

    Raises:
        ValueError: the dataset and ``rtff_episodes.jsonl`` disagree (a write was interrupted).
    """
    info = out / "meta" / "info.json"
    if not info.is_file():
        return 0
    total = int(json.loads(info.read_text())["total_episodes"])
    listed = out / EPISODES_FILE
    lines = listed.read_text().splitlines() if listed.is_file() else []
    if len(lines) != total:
        raise ValueError(
            f"{out} holds {total} episodes but {EPISODES_FILE} lists {len(lines)}: its last "
            "write was interrupted; collect into another --out"
        )
    return total


def write_dataset(out: Path, config: DemoCollectionConfig, indices: list[int]) -> list[dict]:
    """Append the staged episodes ``indices`` (in order) to the LeRobot dataset at ``out``.

    One session: ``LeRobotDataset.create`` (made in the staging folder and moved into ``out``,
    which LeRobot wants new) or the dataset reopened, ``add_frame`` per frame, ``save_episode``
    per episode, ``finalize``; then the episodes' lines and the config go beside LeRobot's meta.
    The staged episodes are read one at a time.

    Returns:
        The episodes' metadata, in order.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.utils import SuppressProgressBars

    vertices = config.run.panel.load().n_vertices
    features = dataset_features(vertices, config.depth.shape(*config.depth_size))
    fresh = dataset_episodes(out) == 0
    if fresh:
        made = out / STAGING / "dataset"
        shutil.rmtree(made, ignore_errors=True)
        dataset = LeRobotDataset.create(
            config.repo_id,
            fps=round(config.run.control_rate_hz),
            features=features,
            root=made,
            robot_type=ROBOT_TYPE,
            use_videos=False,
        )
    else:
        dataset = LeRobotDataset(config.repo_id, root=out)
    metadata = []
    with SuppressProgressBars():
        for index in indices:
            episode = load_staged(out, index)
            for t in range(episode.length):
                frame = {key: value[t] for key, value in episode.frames.items()}
                frame["task"] = config.task
                dataset.add_frame(frame)
            dataset.save_episode()
            metadata.append(episode.metadata)
        dataset.finalize()
    if fresh:
        for part in ("meta", "data"):
            shutil.rmtree(out / part, ignore_errors=True)
            os.replace(made / part, out / part)
        shutil.rmtree(made)
        (out / CONFIG_FILE).write_text(json.dumps(resolved(config), indent=1) + "\n")
    with (out / EPISODES_FILE).open("a") as lines:
        for line in metadata:
            lines.write(json.dumps(line) + "\n")
    return metadata


@dataclass(frozen=True)
class CollectionSummary:
    """What a collection run did.

    Attributes:
        root: the dataset's folder.
        episodes: episodes in the dataset.
        recorded: episodes recorded by this run.
        frames: frames of the episodes this run wrote to the dataset.
        successes: of those, episodes that reached the handoff condition.
        seconds: wall time of this run.
        bytes: size of the dataset's data files.
    """

    root: Path
    episodes: int
    recorded: int
    frames: int
    successes: int
    seconds: float
    bytes: int


def _episode_task(config: DemoCollectionConfig, index: int) -> Episode:
    return record_episode(config, index)


def _recorded(
    indices: list[int], config: DemoCollectionConfig, executor: ExecutorConfig
) -> Iterator[Episode]:
    """The scripted episodes ``indices``, in order, each a task of ``executor``."""
    from app.evaluation.harness import share_the_cores

    with executor.build(start_method="spawn", worker_setup=share_the_cores) as tasks:
        yield from tasks.imap(_episode_task, config, indices)


def _operated(
    indices: list[int],
    config: DemoCollectionConfig,
    operator: Operator,
    wall_clock: WallClock | None,
    control_time: ControlTime,
    announce: Callable[[str], None],
) -> Iterator[Episode]:
    """The teleoperated episodes ``indices`` in turn, until the operator ends the collection."""
    template = config.run.panel.load()
    for index in indices:
        plan = plan_episode(config, template, index)
        announce(
            f"episode {index}: target x={plan.target.x:+.3f} m, y={plan.target.y:+.3f} m, "
            f"yaw={plan.target.yaw_deg:.0f}°; enter = success, backspace = failure, "
            "r = re-wrinkle, esc = stop collecting"
        )
        episode = record_episode(config, index, operator, wall_clock, control_time)
        if episode is None:
            announce(f"episode {index}: dropped; the collection ends here")
            return
        announce(f"episode {index}: {episode.metadata['ended_by']}, {episode.length} frames")
        yield episode


def collect_demos(
    out: str | Path,
    config: DemoCollectionConfig,
    progress: bool = True,
    device: TeleopDevice | None = None,
    wall_clock: WallClock | None = None,
    announce: Callable[[str], None] | None = None,
    executor: ExecutorConfig | None = None,
) -> CollectionSummary:
    """Record, resume or extend the demonstration dataset in ``out``; see the module.

    Args:
        out: the dataset's folder.
        config: the collection.
        progress: show a progress bar.
        device: the teleoperation device of a teleoperated collection (default: built from
            ``config.teleop.device`` on the episodes' :class:`~app.runtime.ControlTime`);
            connected and disconnected here.
        wall_clock: paces teleoperated episodes (default: one of the control period).
        announce: called with what the operator needs to know (the controls, each episode's
            target and end); default: nothing is said.
        executor: where the scripted episodes run, one task each (default: ``config.workers``
            local processes); a teleoperated collection runs here, on the operator's machine.

    Raises:
        ValueError: ``out`` holds demonstrations of other settings, or an interrupted write.
        TeleopDeviceError: the teleoperation device cannot be opened (one line).
    """
    from contextlib import nullcontext

    from tqdm import tqdm

    from control.teleop import TeleopMapping

    if config.teleop is not None and isinstance(executor, RayExecutorConfig):
        raise ValueError("--teleop: the operator's episodes run on this machine; drop --executor")
    executor = executor or LocalExecutorConfig(workers=config.workers)
    out = Path(out)
    staging = out / STAGING
    stored_path = out / CONFIG_FILE if (out / CONFIG_FILE).is_file() else staging / "config.json"
    if stored_path.is_file():
        check_resume(json.loads(stored_path.read_text()), config, out)
    written = dataset_episodes(out)
    todo = [i for i in range(written, config.episodes) if not _staged_path(out, i).is_file()]
    operator = None
    control_time = ControlTime(config.run.control_period_s)
    if config.teleop is not None and todo:
        if device is None:
            device = config.teleop.device.build(control_time)
        operator = Operator(device, TeleopMapping(config.teleop.mapping))
    announce = announce or (lambda text: None)
    staging.mkdir(parents=True, exist_ok=True)
    (staging / "config.json").write_text(json.dumps(resolved(config), indent=1) + "\n")
    started = time.perf_counter()
    with (
        device if operator is not None else nullcontext(),
        tqdm(
            total=max(config.episodes - written, 0),
            initial=max(config.episodes - written - len(todo), 0),
            desc="collect-demos",
            unit="episode",
            disable=not progress,
        ) as bar,
    ):
        if operator is not None:
            announce(device.describe())
            episodes = _operated(todo, config, operator, wall_clock, control_time, announce)
        else:
            episodes = _recorded(todo, config, executor)
        successes = 0
        for made, episode in enumerate(episodes, start=1):
            stage(out, episode)
            successes += episode.metadata["success"]
            bar.update(1)
            bar.set_postfix(handoff=f"{successes}/{made}")
    pending = []
    for index in range(written, config.episodes):
        if not _staged_path(out, index).is_file():
            break
        pending.append(index)
    metadata = write_dataset(out, config, pending) if pending else []
    shutil.rmtree(staging)
    size = sum(p.stat().st_size for p in (out / "data").rglob("*.parquet"))
    return CollectionSummary(
        root=out,
        episodes=written + len(pending),
        recorded=len(set(todo) & set(pending)),
        frames=sum(m["frames"] for m in metadata),
        successes=sum(bool(m["success"]) for m in metadata),
        seconds=time.perf_counter() - started,
        bytes=size,
    )
