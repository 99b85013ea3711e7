"""The synthetic depth–mesh dataset of the mesh predictor (made by ``rtff generate-data``).

Each sample is made in a fresh :class:`~hardware.sim.world.SimWorld` and goes through the same
perception code as a real frame:

1. Domain randomisation: a material drawn from :class:`MaterialRanges`, a template scale from
   ``scale_range``, a panel position and a neckline orientation, and one manipulation kind
   (:data:`MANIPULATIONS`).
2. The panel is manipulated. The kinds of :mod:`hardware.sim.initial_states` pin patches of the
   cloth: ``pinch_drag`` (one hand, lifted), ``compress`` and ``shear`` (two hands, on the
   table) and ``lift_drop`` (a random drop); ``two_hand_lift`` lifts two patches of such a
   wrinkled state, moves them (together or towards each other) and lowers them. The pad kinds,
   ``pad_drag`` (one pad) and
   ``two_pad_drag`` (both pads moving together, towards or away from each other, or shearing),
   start from such a wrinkled state and drag it with the robot's pads through the
   :class:`~hardware.interfaces.DualArm` interface, as on the robot: the pads press with a random
   force, drag, and then either keep pressing (the state mid-manipulation) or lift off.
   After a pinning kind each pad is placed over the fabric (pressing on it or hovering above
   it) with probability ``pad_over_fabric``, otherwise at home, so the pads and arms occlude the
   view as on the robot. These manipulations are those of :mod:`hardware.sim.manipulations`.
3. The world's camera renders an RGB-D frame (with its sensor noise) and the arms' states are
   read through the interfaces.
4. :class:`~perception.segmentation.GeometricSegmenter` masks the fabric (removing the pads by
   their poses), :func:`~perception.pointcloud.segmented_cloud` builds ``Q^SIM`` and
   :func:`~perception.rasterize.rasterize_points` renders ``D^SIM``; the true mesh ``M^SIM`` is
   stored in the same local frame.

Sample ``i`` is drawn from its own seed ``SeedSequence([seed, i, attempt])`` (an attempt whose
state generation, segmentation or framing fails moves on to the next), so a dataset is the same
for any number of workers, and a resumed or extended generation continues exactly. The on-disk
format is documented in :mod:`perception.datasets`.
"""

from __future__ import annotations

import dataclasses
import gc
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from app.executors import Executor, ExecutorConfig, LocalExecutorConfig
from control.impedance import ImpedanceController
from hardware.sim import initial_states, manipulations
from hardware.sim.camera import CameraConfig
from hardware.sim.initial_states import InitialStateConfig
from hardware.sim.manipulations import PadDragConfig, TwoHandLiftConfig, check_range
from hardware.sim.materials import FabricMaterial, load_material
from hardware.sim.physics import PhysicsConfig
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.datasets import DatasetWriter, Sample, raster_header, template_header
from perception.pointcloud import CloudConfig, EmptyCloudError, segmented_cloud
from perception.provenance import code_version
from perception.rasterize import DATASET_RESOLUTION, RasterConfig, rasterize_points
from perception.segmentation import GeometricSegmenter, GeometricSegmenterConfig
from perception.template import DEFAULT_VERTEX_COUNT, TemplateMesh, default_template

PAD_MANIPULATIONS = ("pad_drag", "two_pad_drag")
LIFT_MANIPULATIONS = ("two_hand_lift",)
MANIPULATIONS = (*initial_states.MANIPULATIONS, *LIFT_MANIPULATIONS, *PAD_MANIPULATIONS)
MATERIAL_FIELDS = (
    "thickness_m",
    "areal_density_kg_m2",
    "youngs_modulus_pa",
    "poisson_ratio",
    "bending_stiffness_nm",
)
RANDOMISED_FIELDS = MATERIAL_FIELDS[:4]
MAX_ATTEMPTS = 5


@dataclass(frozen=True)
class MaterialRanges:
    """Uniform ranges of the randomised material parameters.

    The defaults are the method's range of fabrics (thickness 0.23–0.40 mm, areal density
    0.14–0.23 kg/m², Young's modulus 12.43–21.81 MPa). Friction and damping are those of ``base``;
    bending stiffness follows from the drawn thickness, modulus and Poisson ratio.

    Attributes:
        thickness_m: thickness range, m.
        areal_density_kg_m2: areal density range, kg/m².
        youngs_modulus_pa: Young's modulus range, Pa.
        poisson_ratio: Poisson ratio range, within [0, 0.5).
        base: preset name or YAML path of the material the other parameters come from.
    """

    thickness_m: tuple[float, float] = (0.00023, 0.00040)
    areal_density_kg_m2: tuple[float, float] = (0.14, 0.23)
    youngs_modulus_pa: tuple[float, float] = (12.43e6, 21.81e6)
    poisson_ratio: tuple[float, float] = (0.3, 0.3)
    base: str = "default"

    def __post_init__(self) -> None:
        for name in RANDOMISED_FIELDS:
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        for name in ("thickness_m", "areal_density_kg_m2", "youngs_modulus_pa"):
            check_range(getattr(self, name), name)
        check_range(self.poisson_ratio, "poisson_ratio", strict=False)
        if not self.poisson_ratio[1] < 0.5:
            raise ValueError(f"poisson_ratio must lie in [0, 0.5), got {self.poisson_ratio}")

    @classmethod
    def spanning(
        cls, materials: Sequence[str | FabricMaterial], widen: float = 0.0
    ) -> MaterialRanges:
        """The ranges spanned by some materials, each end moved out by a fraction ``widen``.

        Args:
            materials: preset names, YAML paths or materials; the first is the ``base``.
            widen: relative widening of every range (0.1: 10 % below the least and above the
                largest value); the Poisson ratio stays below 0.5.

        Raises:
            ValueError: no material, or a negative ``widen``.
        """
        if not materials:
            raise ValueError("spanning needs at least one material")
        if widen < 0.0:
            raise ValueError(f"widen must be >= 0, got {widen}")
        loaded = [load_material(m) for m in materials]
        ranges = {}
        for name in RANDOMISED_FIELDS:
            values = [getattr(m, name) for m in loaded]
            ranges[name] = (min(values) * (1.0 - widen), max(values) * (1.0 + widen))
        low, high = ranges["poisson_ratio"]
        ranges["poisson_ratio"] = (low, min(high, 0.49))
        base = materials[0]
        return cls(**ranges, base=base if isinstance(base, str) else base.name)

    def draw(self, rng: np.random.Generator) -> FabricMaterial:
        """A random material within the ranges."""
        values = {name: float(rng.uniform(*getattr(self, name))) for name in RANDOMISED_FIELDS}
        return dataclasses.replace(
            load_material(self.base), name="randomised", bending_stiffness_nm=None, **values
        )


@dataclass(frozen=True)
class GenerateDataConfig:
    """What ``rtff generate-data`` makes.

    Attributes:
        count: number of samples.
        seed: dataset seed.
        workers: worker processes.
        shard_size: samples per shard file.
        template_vertices: vertices of the default panel's template (when no template is given).
        scale_range: uniform range of the template scale.
        materials: material randomisation.
        manipulations: manipulation kinds to draw from (:data:`MANIPULATIONS`).
        pad_drag: parameters of the pad manipulations.
        two_hand_lift: parameters of ``two_hand_lift``.
        position_range_m: the panel centroid is uniform in ``[-a, a] x [-b, b]``, metres.
        pad_over_fabric: after a pinning manipulation, probability that a pad is placed over the
            fabric (else at home).
        pad_pressing: probability that a pad placed over the fabric rests on it (else it hovers).
        world: the simulated world (camera, physics, initial-state generator); its material and
            seed are replaced by drawn ones.
        segmenter: segmentation parameters (its pad footprint is set from the world's pads).
        cloud: point-cloud parameters.
        raster: image size, extent and normalisation of ``D^SIM`` (the resolution is stored in
            the manifest).
    """

    count: int = 1000
    seed: int = 0
    workers: int = 1
    shard_size: int = 100
    template_vertices: int = DEFAULT_VERTEX_COUNT
    scale_range: tuple[float, float] = (0.95, 1.05)
    materials: MaterialRanges = field(default_factory=MaterialRanges)
    manipulations: tuple[str, ...] = MANIPULATIONS
    pad_drag: PadDragConfig = field(default_factory=PadDragConfig)
    two_hand_lift: TwoHandLiftConfig = field(default_factory=TwoHandLiftConfig)
    position_range_m: tuple[float, float] = (0.1, 0.08)
    pad_over_fabric: float = 0.8
    pad_pressing: float = 0.5
    world: SimWorldConfig = field(default_factory=SimWorldConfig)
    segmenter: GeometricSegmenterConfig = field(default_factory=GeometricSegmenterConfig)
    cloud: CloudConfig = field(default_factory=CloudConfig)
    raster: RasterConfig = field(default_factory=lambda: RasterConfig(DATASET_RESOLUTION))

    def __post_init__(self) -> None:
        if self.count < 1 or self.workers < 1 or self.shard_size < 1:
            raise ValueError(
                "count, workers and shard_size must be >= 1, got "
                f"{self.count}, {self.workers}, {self.shard_size}"
            )
        object.__setattr__(self, "scale_range", tuple(float(v) for v in self.scale_range))
        object.__setattr__(self, "manipulations", tuple(self.manipulations))
        check_range(self.scale_range, "scale_range")
        unknown = sorted(set(self.manipulations) - set(MANIPULATIONS))
        if not self.manipulations or unknown:
            raise ValueError(
                f"manipulations must be a non-empty subset of {MANIPULATIONS}, "
                f"got {self.manipulations}"
            )
        if len(self.position_range_m) != 2 or min(self.position_range_m) < 0:
            raise ValueError(
                f"position_range_m must be two values >= 0, got {self.position_range_m}"
            )
        for name in ("pad_over_fabric", "pad_pressing"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability, got {getattr(self, name)}")

    @classmethod
    def test_size(cls, count: int = 200, seed: int = 0, workers: int = 1) -> GenerateDataConfig:
        """A cheap configuration for tests: a 60-vertex panel, coarse physics, small images.

        ``pinch_drag`` and ``shear`` are left out: on so coarse a panel they leave it flat,
        which the initial-state generator rejects.
        """
        physics = PhysicsConfig(low_level_rate_hz=200.0)
        world = SimWorldConfig(
            physics=physics,
            camera=CameraConfig(width=160, height=120),
            initial_state=InitialStateConfig(
                min_manipulations=1,
                max_manipulations=1,
                settle_s=0.05,
                final_settle_s=0.2,
                max_flatness=0.995,
                min_flatness=0.0,
                pinch_radius_m=0.1,
                physics=physics,
            ),
        )
        return cls(
            count=count,
            seed=seed,
            workers=workers,
            shard_size=50,
            template_vertices=60,
            manipulations=("compress", "lift_drop", *LIFT_MANIPULATIONS, *PAD_MANIPULATIONS),
            pad_drag=PadDragConfig(drag_s=(0.2, 0.4), press_s=0.1, release_s=0.1),
            world=world,
            segmenter=GeometricSegmenterConfig(plane_iterations=20, plane_sample_points=300),
            cloud=CloudConfig(max_points=800, voxel_size_m=0.01, min_points=10),
            raster=RasterConfig(resolution=32, fill_radius_m=0.03),
        )

    def header(self, template: TemplateMesh) -> dict:
        """The dataset manifest's header of this configuration (count and workers excluded)."""
        generator = dataclasses.asdict(self)
        for name in ("count", "workers"):
            generator.pop(name)
        camera = self.world.camera
        return {
            "template": template_header(template),
            "raster": raster_header(self.raster),
            "camera": {
                **dataclasses.asdict(camera.intrinsics),
                "camera_to_world": np.asarray(camera.camera_to_world).tolist(),
            },
            "material_fields": list(MATERIAL_FIELDS),
            "manipulations": list(MANIPULATIONS),
            "generator": generator,
        }


def sample_seed(seed: int, index: int, attempt: int = 0) -> int:
    """The seed of attempt ``attempt`` at sample ``index`` of a dataset seeded ``seed``."""
    state = np.random.SeedSequence([seed, index, attempt]).generate_state(2, dtype=np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1


def make_sample(index: int, config: GenerateDataConfig, template: TemplateMesh) -> Sample:
    """Generate sample ``index`` (deterministic; see the module docstring).

    Raises:
        RuntimeError: none of ``MAX_ATTEMPTS`` attempts gave a usable sample.
    """
    errors = []
    for attempt in range(MAX_ATTEMPTS):
        seed = sample_seed(config.seed, index, attempt)
        try:
            return _attempt(index, seed, config, template)
        except _RejectedError as error:
            errors.append(f"seed {seed}: {error}")
        finally:
            # A SimWorld holds reference cycles (world <-> ground truth, camera scene) whose
            # frame buffers would otherwise pile up, tens of MB a sample, until a full
            # collection happens to run.
            gc.collect()
    raise RuntimeError(f"sample {index} failed {MAX_ATTEMPTS} times: " + "; ".join(errors))


class _RejectedError(Exception):
    """An attempt gave no usable sample (the next attempt draws anew)."""


def _attempt(index: int, seed: int, config: GenerateDataConfig, template: TemplateMesh) -> Sample:
    rng = np.random.default_rng(seed)
    material = config.materials.draw(rng)
    scale = float(rng.uniform(*config.scale_range))
    kind = config.manipulations[int(rng.integers(len(config.manipulations)))]
    pinning = (kind,) if kind in initial_states.MANIPULATIONS else _pinning_kinds(config)
    world_config = dataclasses.replace(
        config.world,
        material=material,
        seed=int(rng.integers(2**31)),
        initial_state=dataclasses.replace(config.world.initial_state, manipulations=pinning),
    )
    panel = template.scaled(scale) if scale != 1.0 else template
    world = SimWorld(world_config, panel, (ImpedanceController(), ImpedanceController()))
    a, b = config.position_range_m
    try:
        vertices = world.reset(
            position=(float(rng.uniform(-a, a)), float(rng.uniform(-b, b))),
            neckline_deg=float(rng.uniform(0.0, 360.0)),
        )
    except (RuntimeError, ValueError) as error:  # no acceptable state, or out of view
        raise _RejectedError(str(error)) from error
    world.arms.connect()
    try:
        if kind in PAD_MANIPULATIONS:
            n_pads = 1 if kind == "pad_drag" else 2
            manipulations.drag_with_pads(world, vertices, n_pads, config.pad_drag, rng)
        else:
            if kind in LIFT_MANIPULATIONS:
                vertices = manipulations.lift_two_patches(
                    world, vertices, config.two_hand_lift, rng
                )
            pads = manipulations.random_pad_poses(
                world, vertices, rng, config.pad_over_fabric, config.pad_pressing
            )
            world.reset(vertices, pad_positions=pads)
    except manipulations.ManipulationError as error:
        raise _RejectedError(str(error)) from error
    truth = world.truth.vertices()
    _check_in_view(truth, world_config.initial_state)
    world.camera.connect()
    frame = world.camera.read()
    arms = world.arms.read()
    segmenter = GeometricSegmenter(
        config.segmenter.with_round_pads(world_config.physics.pad_radius_m)
    )
    mask = segmenter.segment(frame, [arms.left, arms.right])
    try:
        cloud = segmented_cloud(frame, mask, config.cloud)
    except EmptyCloudError as error:
        raise _RejectedError(str(error)) from error
    mesh = cloud.centralisation.to_local(truth)
    half = config.raster.extent_m / 2.0
    if np.abs(mesh[:, :2]).max() >= half:
        raise _RejectedError(f"the mesh leaves the {config.raster.extent_m} m image window")
    return Sample(
        index=index,
        seed=seed,
        depth=rasterize_points(cloud.points, config.raster),
        mesh=mesh,
        points=cloud.points,
        offset=cloud.centralisation.offset,
        material=np.array([getattr(material, name) for name in MATERIAL_FIELDS]),
        scale=scale,
        manipulation=kind,
    )


def _pinning_kinds(config: GenerateDataConfig) -> tuple[str, ...]:
    """The pinning kinds that make the wrinkled start of a pad manipulation."""
    chosen = tuple(k for k in config.manipulations if k in initial_states.MANIPULATIONS)
    return chosen or initial_states.MANIPULATIONS


def _check_in_view(vertices: np.ndarray, config: InitialStateConfig) -> None:
    half_x, half_y = config.field_of_view_half_extent_m
    if np.abs(vertices[:, 0]).max() > half_x or np.abs(vertices[:, 1]).max() > half_y:
        raise _RejectedError("the manipulated panel left the field of view")


@dataclass(frozen=True)
class GenerationSummary:
    """What a generation run did.

    Attributes:
        root: the dataset directory.
        count: samples in the dataset.
        generated: samples made by this run (the rest were on disk already).
        seconds: wall time of this run.
        bytes: total size of the shard files.
    """

    root: Path
    count: int
    generated: int
    seconds: float
    bytes: int

    @property
    def samples_per_second(self) -> float:
        """Samples made per second of this run."""
        return self.generated / self.seconds if self.seconds > 0 else 0.0

    @property
    def bytes_per_1000_samples(self) -> float:
        """Disk size per 1,000 samples."""
        return 1000.0 * self.bytes / self.count


def sample_task(shared: tuple[Callable, GenerateDataConfig, TemplateMesh], index: int) -> Sample:
    """One executor task of a generation: sample ``index`` by ``make(index, config, template)``.

    Args:
        shared: ``(make, config, template)``, the same for every task of a run.
        index: the sample's index.
    """
    make, config, template = shared
    return make(index, config, template)


def generate_data(
    out: str | Path,
    config: GenerateDataConfig,
    template: TemplateMesh | None = None,
    progress: bool = True,
    executor: ExecutorConfig | None = None,
    make: Callable[[int, GenerateDataConfig, TemplateMesh], Sample] = make_sample,
) -> GenerationSummary:
    """Generate, resume or extend a dataset in ``out``; see the module docstring.

    Complete shards already in ``out`` are kept when the configuration is the same (a larger
    ``count`` extends the dataset); a shard is written, atomically, when all its samples are
    made, so an interrupted run leaves complete shards only and loses at most those in
    progress. One task per sample; this process writes every file, whichever executor made
    the samples.

    Args:
        out: the dataset directory.
        config: what to generate.
        template: the panel (default: the shipped panel with ``config.template_vertices``).
        progress: show a tqdm progress bar (samples made, over the whole dataset).
        executor: where the samples are made (default: ``config.workers`` local processes).
        make: makes one sample (a module-level function, so workers can import it).

    Raises:
        perception.datasets.DatasetFormatError: ``out`` holds a dataset of another configuration.
    """
    template = template or default_template(n_vertices=config.template_vertices)
    executor = executor or LocalExecutorConfig(config.workers)
    with executor.build(start_method="fork") as pool:
        return _generate(Path(out), config, template, progress, pool, make)


def _generate(
    out: Path,
    config: GenerateDataConfig,
    template: TemplateMesh,
    progress: bool,
    pool: Executor,
    make: Callable[[int, GenerateDataConfig, TemplateMesh], Sample],
) -> GenerationSummary:
    from tqdm import tqdm

    provenance = {
        "code": code_version(),
        "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "count": config.count,
        "workers": config.workers,
        "executor": pool.describe(),
    }
    writer = DatasetWriter(
        out, config.header(template), config.count, config.shard_size, template, provenance
    )
    pending = [k for k in range(writer.n_shards) if not writer.is_done(k)]
    todo = [i for k in pending for i in writer.shard_range(k)]
    start = time.perf_counter()
    with tqdm(
        total=config.count,
        initial=config.count - len(todo),
        desc="generate-data",
        unit="sample",
        disable=not progress,
    ) as bar:
        buffer: dict[int, list[Sample]] = {}
        for _, sample in pool.map_unordered(sample_task, (make, config, template), todo):
            shard = sample.index // config.shard_size
            buffer.setdefault(shard, []).append(sample)
            if len(buffer[shard]) == len(writer.shard_range(shard)):
                writer.write(shard, sorted(buffer.pop(shard), key=lambda s: s.index))
            bar.update(1)
    seconds = time.perf_counter() - start
    writer.finish()
    size = sum(p.stat().st_size for p in Path(out).glob("shard-*.npz"))
    return GenerationSummary(Path(out), config.count, len(todo), seconds, size)
