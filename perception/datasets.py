"""The synthetic depth–mesh dataset: on-disk format, writer, reader, torch Dataset, augmentations.

On-disk format (``FORMAT`` version ``FORMAT_VERSION``), one directory::

    manifest.json
    template.npz
    shard-00000.npz
    shard-00001.npz
    ...

``manifest.json`` holds ``format``, ``version``, ``complete`` (false while a generation is under
way), ``count`` (samples), ``shard_size``, ``splits`` (samples per split), ``shards`` (a list of
``{"file", "first_index", "count"}``) and a ``header`` that fixes what the samples mean:
``template`` (name, vertex and face counts, keypoint indices, a SHA-1 of its vertices),
``raster`` (the :class:`~perception.rasterize.RasterConfig` of the images), ``camera``
(intrinsics and camera-to-world of the rendering camera), ``material_fields`` (the names of the
columns of ``material``), ``manipulations`` (the names ``manipulation`` indexes) and
``generator`` (the generation config and seed). Resuming a generation requires an identical
header. ``provenance`` lists what made each run of the generation (code version and start time;
absent in datasets made before it was recorded).

``template.npz`` (written by the generator; :func:`read_template`) holds the template mesh the
samples share: ``vertices`` (N, 3), ``faces`` (F, 3), ``edges`` (E, 2), ``rest_lengths`` (E,),
``boundary`` (B,), ``outline`` (M, 2), ``keypoint_names`` and ``keypoint_indices``, ``name``.
A sample of ``scale`` s is a deformation of the template scaled by s.

Shard ``k`` holds samples ``k * shard_size`` up to ``(k + 1) * shard_size - 1`` as a compressed
``.npz`` with K samples:

==================  ====================  =====================================================
key                 shape, dtype          meaning
==================  ====================  =====================================================
``index``           (K,) int64            global sample index
``seed``            (K,) int64            the sample's own seed (regenerates it alone)
``split``           (K,) uint8            0 train, 1 val, 2 test (:func:`split_of`)
``depth``           (K, R, R) float16     ``D^SIM`` normalised as in :mod:`perception.rasterize`
``mesh``            (K, N, 3) float32     true mesh ``M^SIM`` in the image's local frame, m
``keypoints``       (K, N_k, 3) float32   the mesh's keypoint vertices (manifest order), m
``offset``          (K, 3) float64        local-to-world shift: ``world = local + offset``
``points``          (ΣM, 3) float32       ``Q^SIM`` of every sample, concatenated, local frame
``point_counts``    (K,) int64            number of points of each sample in ``points``
``material``        (K, F) float64        material parameters (``material_fields``)
``scale``           (K,) float64          template scale of the sample
``manipulation``    (K,) uint8            index into ``manipulations``
==================  ====================  =====================================================

The split of a sample depends on its index only (``index % 10``: 0–7 train, 8 val, 9 test), so
it is 80/10/10, deterministic, and stable when a dataset is extended.

Augmentations (section V-A of the method) are composable, seeded transforms on a
``(depth, mesh)`` pair: :class:`GaussianDepthNoise`, :class:`RandomRotation` (the image about its
centre and the mesh about the local origin, together), :class:`RandomOcclusion` (shapes of
several kinds and sizes up to a controlled occluded fraction of the fabric's pixels) and
:class:`PixelZVariation` (a smooth random height field on the fabric).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from perception.rasterize import RasterConfig
from perception.template import TemplateMesh

FORMAT = "rtff-depth-mesh"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
TEMPLATE_FILE = "template.npz"
SPLITS = ("train", "val", "test")


def split_of(index: int) -> str:
    """The split of a sample index: 80 % train, 10 % val, 10 % test, by ``index % 10``."""
    remainder = index % 10
    return "train" if remainder < 8 else ("val" if remainder == 8 else "test")


def shard_name(shard: int) -> str:
    """File name of shard number ``shard``."""
    return f"shard-{shard:05d}.npz"


@dataclass(frozen=True)
class Sample:
    """One depth–mesh pair and what made it.

    Attributes:
        index: global sample index.
        seed: the sample's own seed.
        depth: (R, R) ``D^SIM``.
        mesh: (N, 3) ``M^SIM`` in the image's local frame, metres.
        points: (M, 3) ``Q^SIM`` in the local frame, metres.
        offset: (3,) ``world = local + offset``.
        material: (F,) material parameters in the order of the manifest's ``material_fields``.
        scale: template scale.
        manipulation: name of the randomised manipulation that made the state.
    """

    index: int
    seed: int
    depth: np.ndarray
    mesh: np.ndarray
    points: np.ndarray
    offset: np.ndarray
    material: np.ndarray
    scale: float
    manipulation: str


def template_header(template: TemplateMesh) -> dict:
    """The manifest's description of a template (identifies it by a hash of its vertices)."""
    digest = hashlib.sha1(np.ascontiguousarray(template.vertices, dtype=np.float64)).hexdigest()
    return {
        "name": template.name,
        "n_vertices": int(template.n_vertices),
        "n_faces": int(len(template.faces)),
        "keypoints": {name: int(i) for name, i in template.keypoints.items()},
        "vertices_sha1": digest,
    }


def write_shard(path: Path, samples: Sequence[Sample], header: dict) -> None:
    """Write samples as one compressed shard, atomically (a temporary file, then a rename)."""
    if not samples:
        raise ValueError("a shard needs at least one sample")
    keypoint_indices = np.fromiter(header["template"]["keypoints"].values(), dtype=int)
    manipulations = header["manipulations"]
    arrays = {
        "index": np.array([s.index for s in samples], dtype=np.int64),
        "seed": np.array([s.seed for s in samples], dtype=np.int64),
        "split": np.array([SPLITS.index(split_of(s.index)) for s in samples], dtype=np.uint8),
        "depth": np.stack([s.depth for s in samples]).astype(np.float16),
        "mesh": np.stack([s.mesh for s in samples]).astype(np.float32),
        "keypoints": np.stack([s.mesh[keypoint_indices] for s in samples]).astype(np.float32),
        "offset": np.stack([s.offset for s in samples]).astype(np.float64),
        "points": np.concatenate([s.points for s in samples]).astype(np.float32),
        "point_counts": np.array([len(s.points) for s in samples], dtype=np.int64),
        "material": np.stack([s.material for s in samples]).astype(np.float64),
        "scale": np.array([s.scale for s in samples], dtype=np.float64),
        "manipulation": np.array(
            [manipulations.index(s.manipulation) for s in samples], dtype=np.uint8
        ),
    }
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(temporary, "wb") as handle:
        np.savez_compressed(handle, **arrays)
    os.replace(temporary, path)


def read_shard(path: Path, header: dict) -> list[Sample]:
    """All samples of a shard."""
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    starts = np.concatenate([[0], np.cumsum(arrays["point_counts"])])
    manipulations = header["manipulations"]
    return [
        Sample(
            index=int(arrays["index"][k]),
            seed=int(arrays["seed"][k]),
            depth=arrays["depth"][k].astype(np.float32),
            mesh=arrays["mesh"][k],
            points=arrays["points"][starts[k] : starts[k + 1]],
            offset=arrays["offset"][k],
            material=arrays["material"][k],
            scale=float(arrays["scale"][k]),
            manipulation=manipulations[int(arrays["manipulation"][k])],
        )
        for k in range(len(arrays["index"]))
    ]


class DatasetFormatError(ValueError):
    """A dataset directory is missing, incomplete, of another format, or does not match."""


def read_manifest(root: str | Path) -> dict:
    """The manifest of a dataset directory.

    Raises:
        DatasetFormatError: no manifest, or not this format and version.
    """
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise DatasetFormatError(f"{root} is not a dataset: {MANIFEST} is missing")
    manifest = json.loads(path.read_text())
    if manifest.get("format") != FORMAT or manifest.get("version") != FORMAT_VERSION:
        raise DatasetFormatError(
            f"{path}: expected format {FORMAT!r} version {FORMAT_VERSION}, got "
            f"{manifest.get('format')!r} version {manifest.get('version')}"
        )
    return manifest


def write_template(root: str | Path, template: TemplateMesh) -> Path:
    """Store a dataset's template mesh as ``template.npz`` (atomically); returns its path."""
    path = Path(root) / TEMPLATE_FILE
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(temporary, "wb") as handle:
        np.savez(
            handle,
            vertices=template.vertices,
            faces=template.faces,
            edges=template.edges,
            rest_lengths=template.rest_lengths,
            boundary=template.boundary,
            outline=template.outline,
            keypoint_names=np.array(list(template.keypoints), dtype=str),
            keypoint_indices=np.array(list(template.keypoints.values()), dtype=np.int64),
            name=np.array(template.name),
        )
    os.replace(temporary, path)
    return path


def dataset_template(root: str | Path) -> TemplateMesh:
    """The template a dataset's samples deform: its stored one, else the shipped panel.

    A dataset written before templates were stored is of the shipped panel, with the vertex
    count of its manifest.
    """
    try:
        return read_template(root)
    except DatasetFormatError:
        from perception.template import default_template

        return default_template(n_vertices=read_manifest(root)["header"]["template"]["n_vertices"])


def read_template(root: str | Path) -> TemplateMesh:
    """The template mesh of a dataset directory.

    Raises:
        DatasetFormatError: no ``template.npz``, or it is not the template of the manifest.
    """
    path = Path(root) / TEMPLATE_FILE
    if not path.is_file():
        raise DatasetFormatError(f"{root} has no {TEMPLATE_FILE}")
    with np.load(path) as data:
        template = TemplateMesh(
            vertices=data["vertices"],
            faces=data["faces"],
            edges=data["edges"],
            rest_lengths=data["rest_lengths"],
            boundary=data["boundary"],
            keypoints={
                str(k): int(i)
                for k, i in zip(data["keypoint_names"], data["keypoint_indices"], strict=True)
            },
            outline=data["outline"],
            name=str(data["name"]),
        )
    if template_header(template) != read_manifest(root)["header"]["template"]:
        raise DatasetFormatError(f"{path} is not the template the manifest describes")
    return template


class DatasetWriter:
    """Writes a dataset shard by shard, so that an interrupted generation can resume.

    Args:
        root: the dataset directory (created if needed).
        header: what the samples mean (see the module docstring); an existing dataset in
            ``root`` must have the same header and shard size.
        count: total number of samples.
        shard_size: samples per shard.
        template: the samples' template mesh, stored as ``template.npz`` when given.
        provenance: what made this run of the generation (code version, time), appended to the
            manifest's ``provenance`` list (a resumed dataset lists every run).

    Raises:
        DatasetFormatError: ``root`` holds a dataset with another header or shard size.
    """

    def __init__(
        self,
        root: str | Path,
        header: dict,
        count: int,
        shard_size: int,
        template: TemplateMesh | None = None,
        provenance: dict | None = None,
    ) -> None:
        if count < 1 or shard_size < 1:
            raise ValueError(f"need count >= 1 and shard_size >= 1, got {count}, {shard_size}")
        self.root = Path(root)
        self.header = json.loads(json.dumps(header))
        self.count = count
        self.shard_size = shard_size
        self.root.mkdir(parents=True, exist_ok=True)
        self.provenance: list[dict] = []
        if (self.root / MANIFEST).exists():
            existing = read_manifest(self.root)
            if existing["header"] != self.header or existing["shard_size"] != shard_size:
                raise DatasetFormatError(
                    f"{self.root} holds a dataset made with another configuration; "
                    "use a new directory or the same settings to resume"
                )
            self.provenance = list(existing.get("provenance", []))
        if provenance is not None:
            self.provenance.append(json.loads(json.dumps(provenance)))
        if template is not None and template_header(template) != self.header["template"]:
            raise ValueError("template does not match the header's template description")
        self._write_manifest(complete=False)
        if template is not None:
            write_template(self.root, template)

    @property
    def n_shards(self) -> int:
        """Number of shards of the full dataset."""
        return -(-self.count // self.shard_size)

    def shard_range(self, shard: int) -> range:
        """Sample indices of a shard."""
        start = shard * self.shard_size
        return range(start, min(start + self.shard_size, self.count))

    def is_done(self, shard: int) -> bool:
        """Whether a shard is on disk with the expected samples (a resumed run skips it)."""
        path = self.root / shard_name(shard)
        if not path.is_file():
            return False
        try:
            with np.load(path) as data:
                return np.array_equal(data["index"], np.asarray(self.shard_range(shard)))
        except (OSError, ValueError, KeyError):
            return False

    def write(self, shard: int, samples: Sequence[Sample]) -> None:
        """Write one shard."""
        indices = [s.index for s in samples]
        if indices != list(self.shard_range(shard)):
            raise ValueError(f"shard {shard} must hold samples {self.shard_range(shard)}")
        write_shard(self.root / shard_name(shard), samples, self.header)

    def finish(self) -> dict:
        """Write the complete manifest once every shard is done; returns it."""
        missing = [k for k in range(self.n_shards) if not self.is_done(k)]
        if missing:
            raise DatasetFormatError(f"shards {missing} are missing; cannot finish the dataset")
        return self._write_manifest(complete=True)

    def _write_manifest(self, complete: bool) -> dict:
        splits = dict.fromkeys(SPLITS, 0)
        for index in range(self.count):
            splits[split_of(index)] += 1
        manifest = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "complete": complete,
            "count": self.count,
            "shard_size": self.shard_size,
            "splits": splits,
            "shards": [
                {
                    "file": shard_name(k),
                    "first_index": self.shard_range(k).start,
                    "count": len(self.shard_range(k)),
                }
                for k in range(self.n_shards)
            ],
            "header": self.header,
            "provenance": self.provenance,
        }
        temporary = self.root / f".{MANIFEST}.{os.getpid()}.tmp"
        temporary.write_text(json.dumps(manifest, indent=2))
        os.replace(temporary, self.root / MANIFEST)
        return manifest


Transform = Callable[[np.ndarray, np.ndarray, np.random.Generator], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Compose:
    """Apply transforms in order, each with the same generator."""

    transforms: tuple[Transform, ...]

    def __call__(
        self, depth: np.ndarray, mesh: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Transform ``(depth, mesh)``."""
        for transform in self.transforms:
            depth, mesh = transform(depth, mesh, rng)
        return depth, mesh


def _range(value: float | tuple[float, float], name: str, low: float, high: float):
    bounds = (value, value) if np.ndim(value) == 0 else tuple(value)
    if len(bounds) != 2 or not low <= bounds[0] <= bounds[1] <= high:
        raise ValueError(
            f"{name} must be a value or (min, max) within [{low}, {high}], got {value}"
        )
    return float(bounds[0]), float(bounds[1])


@dataclass(frozen=True)
class GaussianDepthNoise:
    """Additive Gaussian noise on the fabric's heights (background pixels stay empty).

    Attributes:
        std_m: noise standard deviation in metres of height.
        raster: the images' normalisation.
    """

    std_m: float = 0.001
    raster: RasterConfig = RasterConfig()

    def __post_init__(self) -> None:
        if self.std_m < 0.0:
            raise ValueError(f"std_m must be >= 0, got {self.std_m}")

    def __call__(self, depth, mesh, rng):
        """Transform ``(depth, mesh)``; the mesh is unchanged."""
        scale = (1.0 - self.raster.floor) / self.raster.max_height_m
        noise = rng.normal(0.0, self.std_m * scale, depth.shape)
        return _add_on_fabric(depth, noise, self.raster), mesh


@dataclass(frozen=True)
class PixelZVariation:
    """A smooth random height field added to the fabric: wrinkle-like pixel-level z changes.

    Attributes:
        amplitude_m: standard deviation of the field, metres.
        correlation_px: Gaussian smoothing radius of the field, pixels.
        raster: the images' normalisation.
    """

    amplitude_m: float = 0.003
    correlation_px: float = 4.0
    raster: RasterConfig = RasterConfig()

    def __post_init__(self) -> None:
        if self.amplitude_m < 0.0 or self.correlation_px <= 0.0:
            raise ValueError(
                "need amplitude_m >= 0 and correlation_px > 0, got "
                f"{self.amplitude_m}, {self.correlation_px}"
            )

    def __call__(self, depth, mesh, rng):
        """Transform ``(depth, mesh)``; the mesh is unchanged."""
        field = cv2.GaussianBlur(
            rng.normal(0.0, 1.0, depth.shape).astype(np.float32), (0, 0), self.correlation_px
        )
        field /= max(float(field.std()), 1e-12)
        scale = (1.0 - self.raster.floor) / self.raster.max_height_m
        return _add_on_fabric(depth, field * self.amplitude_m * scale, self.raster), mesh


def _add_on_fabric(depth: np.ndarray, delta: np.ndarray, raster: RasterConfig) -> np.ndarray:
    occupied = depth > 0.0
    out = depth.astype(np.float32, copy=True)
    out[occupied] = np.clip(depth[occupied] + delta[occupied], raster.floor, 1.0)
    return out


@dataclass(frozen=True)
class RandomRotation:
    """A random rotation about z: the image about its centre and the mesh about the local origin.

    Attributes:
        max_angle_rad: angles are uniform in ``[-max_angle_rad, max_angle_rad]``.
    """

    max_angle_rad: float = np.pi

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_angle_rad <= np.pi:
            raise ValueError(f"max_angle_rad must lie in [0, pi], got {self.max_angle_rad}")

    def __call__(self, depth, mesh, rng):
        """Transform ``(depth, mesh)``."""
        return rotate(depth, mesh, float(rng.uniform(-self.max_angle_rad, self.max_angle_rad)))


def rotate(depth: np.ndarray, mesh: np.ndarray, angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotate a local-frame mesh and its height image about z by ``angle``.

    Counter-clockwise seen from above; the image turns about its centre (the local origin) with
    nearest-neighbour resampling, so no value mixes with the background.
    """
    size = depth.shape[0]
    centre = ((size - 1) / 2.0, (size - 1) / 2.0)
    matrix = cv2.getRotationMatrix2D(centre, np.degrees(angle), 1.0)
    rotated = cv2.warpAffine(
        depth.astype(np.float32),
        matrix,
        (depth.shape[1], size),
        flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0.0,
    )
    c, s = np.cos(angle), np.sin(angle)
    turned = np.asarray(mesh, dtype=np.float64) @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    return rotated, turned.astype(np.asarray(mesh).dtype)


OCCLUDER_SHAPES = ("disc", "ellipse", "rectangle", "bar", "polygon")


def _draw(shape: str, centre, size: float, angle: float, params: np.ndarray, canvas_shape):
    canvas = np.zeros(canvas_shape, dtype=np.uint8)
    cx, cy = float(centre[1]), float(centre[0])
    if size < 0.5:
        return canvas.astype(bool)
    shift = 4
    factor = 1 << shift
    if shape == "disc":
        cv2.circle(
            canvas,
            (round(cx * factor), round(cy * factor)),
            round(size * factor),
            1,
            -1,
            cv2.LINE_8,
            shift,
        )
        return canvas.astype(bool)
    if shape == "polygon":
        angles = np.sort(params[:7] * 2 * np.pi)
        radii = size * (0.5 + 0.5 * params[7:14])
    else:
        ratio = {
            "ellipse": 0.35 + 0.65 * params[0],
            "rectangle": 0.5 + 0.5 * params[0],
            "bar": 0.15 + 0.1 * params[0],
        }[shape]
        half = np.array([size, size * ratio])
        if shape == "ellipse":
            cv2.ellipse(
                canvas,
                (round(cx * factor), round(cy * factor)),
                (round(half[0] * factor), round(half[1] * factor)),
                np.degrees(angle),
                0,
                360,
                1,
                -1,
                cv2.LINE_8,
                shift,
            )
            return canvas.astype(bool)
        if shape == "bar":
            half = half * [2.0, 1.0]
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        angles = np.arctan2(corners[:, 1], corners[:, 0])
        radii = np.linalg.norm(corners, axis=1)
    xs = cx + radii * np.cos(angles + angle)
    ys = cy + radii * np.sin(angles + angle)
    polygon = np.round(np.column_stack([xs, ys]) * factor).astype(np.int32)
    cv2.fillPoly(canvas, [polygon], 1, cv2.LINE_8, shift)
    return canvas.astype(bool)


def occlude(
    depth: np.ndarray,
    fraction: float,
    rng: np.random.Generator,
    shapes: Sequence[str] = OCCLUDER_SHAPES,
    size_range: tuple[float, float] = (0.04, 0.15),
    tolerance: float = 0.005,
) -> tuple[np.ndarray, np.ndarray]:
    """Hide a given fraction of the fabric's pixels behind random shapes.

    Shapes (of the given kinds, sizes a fraction ``size_range`` of the image side, random
    orientation, centred on fabric pixels) are added until the hidden fraction of fabric pixels
    reaches ``fraction``; the last shape is shrunk about its centre by bisection so that the
    fraction lands within ``tolerance`` of the request (up to one pixel's share).

    Returns:
        ``(occluded depth, occluder mask)``; hidden pixels read 0 (no fabric seen).
    """
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"occluded fraction must lie in [0, 1), got {fraction}")
    unknown = set(shapes) - set(OCCLUDER_SHAPES)
    if not shapes or unknown:
        raise ValueError(f"shapes must be among {OCCLUDER_SHAPES}, got {tuple(shapes)}")
    occupied = depth > 0.0
    total = int(occupied.sum())
    occluder = np.zeros(depth.shape, dtype=bool)
    target = fraction * total
    if total == 0 or target < 0.5:
        return depth.copy(), occluder
    fabric_pixels = np.argwhere(occupied)
    for _ in range(1000):
        covered = np.count_nonzero(occluder & occupied)
        if covered >= target - max(tolerance * total, 0.5):
            break
        shape = shapes[int(rng.integers(len(shapes)))]
        centre = fabric_pixels[int(rng.integers(len(fabric_pixels)))]
        size = float(rng.uniform(*size_range)) * depth.shape[0]
        angle = float(rng.uniform(0.0, np.pi))
        drawing = (shape, centre, size, angle, rng.uniform(0.0, 1.0, 14))
        drawn, count = _cover(occluder, occupied, drawing, 1.0)
        if count > target:
            low, high = 0.0, 1.0
            for _ in range(20):
                middle = 0.5 * (low + high)
                if _cover(occluder, occupied, drawing, middle)[1] > target:
                    high = middle
                else:
                    low = middle
            below = _cover(occluder, occupied, drawing, low)
            above = _cover(occluder, occupied, drawing, high)
            drawn = below[0] if target - below[1] <= above[1] - target else above[0]
        occluder = drawn
    out = depth.astype(np.float32, copy=True)
    out[occluder] = 0.0
    return out, occluder


def _cover(occluder: np.ndarray, occupied: np.ndarray, drawing: tuple, scale: float):
    """The occluder with one more shape drawn at ``scale``, and the fabric pixels it hides."""
    shape, centre, size, angle, params = drawing
    drawn = occluder | _draw(shape, centre, scale * size, angle, params, occupied.shape)
    return drawn, np.count_nonzero(drawn & occupied)


@dataclass(frozen=True)
class RandomOcclusion:
    """Synthetic occlusions (pads, arms, anything) over a controlled fraction of the fabric.

    Attributes:
        fraction: occluded fraction of the fabric's pixels, or a (min, max) range to draw from.
        shapes: occluder kinds (:data:`OCCLUDER_SHAPES`).
        size_range: occluder size as a fraction of the image side.
    """

    fraction: float | tuple[float, float] = (0.0, 0.4)
    shapes: tuple[str, ...] = OCCLUDER_SHAPES
    size_range: tuple[float, float] = (0.04, 0.15)

    def __post_init__(self) -> None:
        _range(self.fraction, "fraction", 0.0, 0.95)
        _range(self.size_range, "size_range", 1e-3, 1.0)
        unknown = set(self.shapes) - set(OCCLUDER_SHAPES)
        if not self.shapes or unknown:
            raise ValueError(f"shapes must be among {OCCLUDER_SHAPES}, got {self.shapes}")

    def __call__(self, depth, mesh, rng):
        """Transform ``(depth, mesh)``; the mesh is unchanged."""
        low, high = _range(self.fraction, "fraction", 0.0, 0.95)
        fraction = float(rng.uniform(low, high)) if high > low else low
        occluded, _ = occlude(depth, fraction, rng, self.shapes, self.size_range)
        return occluded, mesh


def training_augmentation(raster: RasterConfig) -> Compose:
    """The method's four augmentations with this project's default strengths."""
    return Compose(
        (
            RandomRotation(),
            PixelZVariation(raster=raster),
            GaussianDepthNoise(raster=raster),
            RandomOcclusion(),
        )
    )


class DepthMeshDataset(Dataset):
    """One split of a dataset directory as a ``torch.utils.data.Dataset``.

    Items are dicts of tensors: ``depth`` (1, R, R) float32, ``mesh`` (N, 3) float32 in the local
    frame (the GAT's target), ``keypoints`` (N_k, 3), ``offset`` (3,) (``world = local +
    offset``) and ``index`` (the global sample index). With a ``transform``, item ``i`` of epoch
    ``e`` is augmented with a generator seeded by ``(seed, e, index)``: reproducible, and
    different every epoch (:meth:`set_epoch`).

    Args:
        root: the dataset directory.
        split: ``"train"``, ``"val"``, ``"test"`` or ``"all"``.
        transform: augmentation applied to ``(depth, mesh)``.
        seed: augmentation seed.

    Raises:
        DatasetFormatError: no complete dataset in ``root``.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        transform: Transform | None = None,
        seed: int = 0,
    ) -> None:
        if split not in (*SPLITS, "all"):
            raise ValueError(f"split must be one of {(*SPLITS, 'all')}, got {split!r}")
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        if not self.manifest["complete"]:
            raise DatasetFormatError(f"{self.root}: the dataset is incomplete (resume generation)")
        self.header = self.manifest["header"]
        self.raster = RasterConfig(**self.header["raster"])
        self.keypoint_indices = np.fromiter(self.header["template"]["keypoints"].values(), int)
        self.indices = [
            i for i in range(self.manifest["count"]) if split == "all" or split_of(i) == split
        ]
        self.transform = transform
        self.seed = seed
        self.epoch = 0
        self._shard_cache = lru_cache(maxsize=2)(self._load_shard)

    def set_epoch(self, epoch: int) -> None:
        """Choose the augmentation draw of this epoch."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.indices)

    def sample(self, item: int) -> Sample:
        """The stored (unaugmented) sample of item ``item``."""
        index = self.indices[item]
        shard = index // self.manifest["shard_size"]
        return self._shard_cache(shard)[index - shard * self.manifest["shard_size"]]

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        sample = self.sample(item)
        depth, mesh = sample.depth, sample.mesh
        if self.transform is not None:
            rng = np.random.default_rng([self.seed, self.epoch, sample.index])
            depth, mesh = self.transform(depth, mesh, rng)
        mesh = np.asarray(mesh, dtype=np.float32)
        return {
            "depth": torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32))[None],
            "mesh": torch.from_numpy(mesh),
            "keypoints": torch.from_numpy(mesh[self.keypoint_indices]),
            "offset": torch.from_numpy(sample.offset.astype(np.float32)),
            "index": torch.tensor(sample.index),
        }

    def _load_shard(self, shard: int) -> list[Sample]:
        return read_shard(self.root / shard_name(shard), self.header)


def raster_header(raster: RasterConfig) -> dict:
    """The manifest's description of the image geometry."""
    return asdict(raster)
