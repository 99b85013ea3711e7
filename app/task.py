"""The task: target poses, where they may lie, how they are drawn, and the method's protocol.

A target is a flat pose of the panel on the table (:class:`TargetPose`: x, y in metres, yaw in
degrees, 0 pointing the neckline to +y). Every target keeps the whole panel ``margin_m`` inside
the part of the table the camera sees (:meth:`~control.safety_filter.SafetyFilterConfig.
visible_table`), so the panel can be seen and reached wherever it is placed.

``rtff run`` draws one random target from its episode seed (:func:`sample_target`); ``rtff
evaluate`` and ``rtff expert-trials`` share the method's protocol (section V-C): 20 targets drawn
once from the protocol seed (:func:`sample_targets`), trial ``i`` pairing initial state ``i`` (the
neckline at 0, 90, 180, 270 degrees times five wrinkle seeds) with target ``i``
(:func:`protocol_trials`). Both samplers are deterministic in their seed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from control.safety_filter import Rectangle
from perception.metrics import place_mesh
from perception.template import TemplateMesh

NECKLINE_ORIENTATIONS_DEG = (0.0, 90.0, 180.0, 270.0)
WRINKLE_SEEDS_PER_ORIENTATION = 5
_TARGET_STREAM = 1  # second seed word of an episode's target draw (its wrinkles use the seed)
_TARGET_DRAWS = 200


@dataclass(frozen=True)
class TargetPose:
    """A flat target pose of the panel on the table.

    Attributes:
        x: x of the template origin (its area centroid) in Σw, m.
        y: y of the template origin in Σw, m.
        yaw_deg: rotation of the template about z, degrees (0: neckline to +y).
    """

    x: float
    y: float
    yaw_deg: float

    def __post_init__(self) -> None:
        for name in ("x", "y", "yaw_deg"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
            object.__setattr__(self, name, float(value))

    def mesh(self, template: TemplateMesh) -> np.ndarray:
        """(N, 3) the flat target mesh ``M*`` of ``template`` at this pose."""
        return place_mesh(template.vertices, self.x, self.y, math.radians(self.yaw_deg))

    def as_tuple(self) -> tuple[float, float, float]:
        """``(x, y, yaw_deg)``."""
        return self.x, self.y, self.yaw_deg


def fits_in_view(
    template: TemplateMesh, pose: TargetPose, view: Rectangle, margin_m: float
) -> bool:
    """Whether the flat panel at ``pose`` lies ``margin_m`` inside ``view``."""
    xy = pose.mesh(template)[:, :2]
    return bool(
        xy[:, 0].min() >= view.x_min + margin_m
        and xy[:, 0].max() <= view.x_max - margin_m
        and xy[:, 1].min() >= view.y_min + margin_m
        and xy[:, 1].max() <= view.y_max - margin_m
    )


def check_targets(
    template: TemplateMesh, targets: Sequence[TargetPose], view: Rectangle, margin_m: float
) -> None:
    """Refuse targets whose panel does not fit ``margin_m`` inside the camera's view of the table.

    Raises:
        ValueError: names the first target that does not fit.
    """
    for k, pose in enumerate(targets):
        if not fits_in_view(template, pose, view, margin_m):
            raise ValueError(
                f"target {k} (x={pose.x}, y={pose.y}, yaw={pose.yaw_deg}°) puts the panel outside "
                f"the camera's view of the table {view} less {margin_m} m"
            )


def sample_target(
    template: TemplateMesh, seed: int, view: Rectangle, margin_m: float
) -> TargetPose:
    """A random target with the whole panel ``margin_m`` inside ``view``, drawn from ``seed``.

    The yaw is uniform on [-180°, 180°); the position uniform over the positions where the turned
    panel fits.

    Raises:
        ValueError: the panel does not fit into the view at the drawn orientations.
    """
    rng = np.random.default_rng((seed, _TARGET_STREAM))
    for _ in range(_TARGET_DRAWS):
        yaw = float(rng.uniform(-180.0, 180.0))
        turned = place_mesh(template.vertices, 0.0, 0.0, math.radians(yaw))[:, :2]
        lower = view.lower + margin_m - turned.min(axis=0)
        upper = view.upper - margin_m - turned.max(axis=0)
        if np.all(lower <= upper):
            x, y = rng.uniform(lower, upper)
            return TargetPose(float(x), float(y), yaw)
    raise ValueError(
        f"the panel ({np.ptp(template.vertices[:, 0]):.2f} m x "
        f"{np.ptp(template.vertices[:, 1]):.2f} m) does not fit into the camera view {view} "
        f"with a {margin_m} m margin"
    )


def sample_targets(
    template: TemplateMesh,
    count: int,
    seed: int,
    view: Rectangle,
    margin_m: float,
    max_draws: int = 100_000,
) -> list[TargetPose]:
    """The protocol's ``count`` distinct targets (any yaw) that fit ``view``, drawn from ``seed``.

    Positions and yaws are drawn uniformly over the view and the circle, rounded (0.1 mm,
    0.01°) so the targets can be written down, and kept when the panel fits.

    Raises:
        ValueError: ``count`` < 1, or the panel fits the view at too few of the poses drawn.
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    rng = np.random.default_rng(seed)
    targets: list[TargetPose] = []
    for _ in range(max_draws):
        pose = TargetPose(
            x=round(float(rng.uniform(view.x_min, view.x_max)), 4),
            y=round(float(rng.uniform(view.y_min, view.y_max)), 4),
            yaw_deg=round(float(rng.uniform(-180.0, 180.0)), 2),
        )
        if fits_in_view(template, pose, view, margin_m) and pose not in targets:
            targets.append(pose)
            if len(targets) == count:
                return targets
    raise ValueError(
        f"the panel ({template.name}) fits the camera view {view} with margin {margin_m} m at "
        f"only {len(targets)} of {count} poses in {max_draws} draws; use a smaller --scale or "
        "explicit --targets"
    )


@dataclass(frozen=True)
class Trial:
    """One trial of the protocol.

    Attributes:
        index: position in the protocol (0-based).
        neckline_deg: neckline orientation of the random wrinkled start, degrees.
        wrinkle_seed: seed of the random wrinkles.
        target: the target pose.
    """

    index: int
    neckline_deg: float
    wrinkle_seed: int
    target: TargetPose


def protocol_trials(targets: Sequence[TargetPose], count: int | None = None) -> list[Trial]:
    """The protocol's trials: trial ``i`` pairs initial state ``i`` with ``targets[i]``.

    Initial state ``i`` has the neckline at ``NECKLINE_ORIENTATIONS_DEG[(i // 5) % 4]`` and
    wrinkle seed ``i``; with more than 20 trials the orientations repeat.

    Raises:
        ValueError: fewer targets than trials.
    """
    count = len(targets) if count is None else count
    if count < 1 or count > len(targets):
        raise ValueError(f"trials must lie in [1, {len(targets)}] (one target each), got {count}")
    per = WRINKLE_SEEDS_PER_ORIENTATION
    orientations = NECKLINE_ORIENTATIONS_DEG
    return [
        Trial(i, orientations[(i // per) % len(orientations)], i, targets[i]) for i in range(count)
    ]


def read_targets(path: str | Path) -> list[TargetPose]:
    """Targets from a JSON file: a list of ``{"x": m, "y": m, "yaw_deg": deg}`` objects.

    Raises:
        ValueError: unreadable JSON, not a non-empty list, or an entry with a missing, unknown or
            non-numeric field; the message names the file, the entry and the field.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"targets file {path} does not exist") from None
    except json.JSONDecodeError as error:
        raise ValueError(f"targets file {path} is not valid JSON: {error}") from error
    if not isinstance(data, list) or not data:
        raise ValueError(f"targets file {path} must hold a non-empty JSON list of targets")
    targets = []
    for k, entry in enumerate(data):
        if not isinstance(entry, dict):
            raise ValueError(
                f"targets file {path}, entry {k}: expected an object with x, y, yaw_deg"
            )
        unknown = sorted(set(entry) - {"x", "y", "yaw_deg"})
        if unknown:
            raise ValueError(f"targets file {path}, entry {k}: unknown fields {unknown}")
        try:
            targets.append(TargetPose(entry.get("x"), entry.get("y"), entry.get("yaw_deg")))
        except ValueError as error:
            raise ValueError(f"targets file {path}, entry {k}: {error}") from None
    return targets
