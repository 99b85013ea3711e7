"""The method's evaluation protocol: seeded targets and the initial states they pair with.

Section V-C of the method: 20 target poses pre-sampled inside the camera's field of view and 20
initial states, the neckline at 0, 90, 180 and 270 degrees times five random-wrinkle seeds; trial
``i`` pairs initial state ``i`` with target ``i``. Targets are drawn once from the protocol seed,
so every variant of one evaluation meets the same trials.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.metrics import target_mesh
from perception.template import TemplateMesh

NECKLINE_ORIENTATIONS_DEG = (0.0, 90.0, 180.0, 270.0)
WRINKLE_SEEDS_PER_ORIENTATION = 5
DEFAULT_FIELD_OF_VIEW = (-0.5, 0.5, -0.4, 0.4)  # x_min, x_max, y_min, y_max on the table, m


@dataclass(frozen=True)
class TargetPose:
    """A target pose of the panel on the table.

    Attributes:
        x: centroid x in Σw, m.
        y: centroid y in Σw, m.
        yaw_deg: rotation of the template about z, degrees.
    """

    x: float
    y: float
    yaw_deg: float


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


def fits_in_view(
    template: TemplateMesh,
    pose: TargetPose,
    field_of_view: tuple[float, float, float, float] = DEFAULT_FIELD_OF_VIEW,
    margin_m: float = 0.02,
) -> bool:
    """Whether the flat panel at ``pose`` lies inside the field of view less ``margin_m``."""
    xy = target_mesh(template, pose.x, pose.y, math.radians(pose.yaw_deg))[:, :2]
    x_min, x_max, y_min, y_max = field_of_view
    return bool(
        xy[:, 0].min() >= x_min + margin_m
        and xy[:, 0].max() <= x_max - margin_m
        and xy[:, 1].min() >= y_min + margin_m
        and xy[:, 1].max() <= y_max - margin_m
    )


def sample_targets(
    template: TemplateMesh,
    count: int,
    seed: int,
    field_of_view: tuple[float, float, float, float] = DEFAULT_FIELD_OF_VIEW,
    margin_m: float = 0.02,
    max_draws: int = 100_000,
) -> list[TargetPose]:
    """``count`` distinct seeded target poses (any yaw) whose panel fits the field of view.

    Raises:
        ValueError: ``count`` < 1, or the panel does not fit the field of view at any pose drawn.
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    rng = np.random.default_rng(seed)
    x_min, x_max, y_min, y_max = field_of_view
    targets: list[TargetPose] = []
    for _ in range(max_draws):
        pose = TargetPose(
            x=round(float(rng.uniform(x_min, x_max)), 4),
            y=round(float(rng.uniform(y_min, y_max)), 4),
            yaw_deg=round(float(rng.uniform(-180.0, 180.0)), 2),
        )
        if fits_in_view(template, pose, field_of_view, margin_m) and pose not in targets:
            targets.append(pose)
            if len(targets) == count:
                return targets
    raise ValueError(
        f"the panel ({template.name}) fits the field of view {field_of_view} with margin "
        f"{margin_m} m at only {len(targets)} of {count} poses in {max_draws} draws; "
        "use a smaller --scale or explicit --targets"
    )


def protocol_trials(targets: list[TargetPose], count: int | None = None) -> list[Trial]:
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
        ValueError: unreadable JSON, not a non-empty list, or an entry with a missing or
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
        values = {}
        for name in ("x", "y", "yaw_deg"):
            value = entry.get(name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(
                    f"targets file {path}, entry {k}: field {name!r} must be a number, "
                    f"got {value!r}"
                )
            if not math.isfinite(value):
                raise ValueError(f"targets file {path}, entry {k}: field {name!r} is not finite")
            values[name] = float(value)
        unknown = sorted(set(entry) - {"x", "y", "yaw_deg"})
        if unknown:
            raise ValueError(f"targets file {path}, entry {k}: unknown fields {unknown}")
        targets.append(TargetPose(**values))
    return targets
