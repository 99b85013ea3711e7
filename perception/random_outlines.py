"""Garment-like panel outlines drawn at random, to train a mesh predictor that serves any panel.

:func:`random_outline` draws one outline of a family of garment pattern pieces — a bodice front
or back, a sleeve, a skirt panel, a pocket, a yoke — with its proportions, size and curves drawn
from ranges wide enough that a model trained across them meets an unseen panel as one more
member. Every family is asymmetric under a half turn (a neckline, a sleeve cap, a hem wider than
the waist, a pocket's point), so the panel's orientation stays observable. Outlines are centred,
at most :data:`MAX_SIDE_M` across (the mesh predictor's image window is 0.8 m) and in metres.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from perception.panel_outline import Outline

MAX_SIDE_M = 0.6
"""Largest width or height of a drawn outline, metres."""

MIN_SIDE_M = 0.18
"""Smallest width or height of a drawn outline, metres."""


def _arc(start: np.ndarray, end: np.ndarray, bulge: float, count: int = 12) -> np.ndarray:
    """Points from ``start`` towards ``end`` (exclusive) on a quadratic curve bulging sideways.

    ``bulge`` is the offset of the curve's middle to the left of the chord, as a fraction of the
    chord's length (negative: to the right).
    """
    chord = end - start
    normal = np.array([-chord[1], chord[0]])
    control = 0.5 * (start + end) + 2.0 * bulge * normal
    t = np.linspace(0.0, 1.0, count, endpoint=False)[:, None]
    return (1 - t) ** 2 * start + 2 * (1 - t) * t * control + t**2 * end


def _path(*segments: np.ndarray) -> np.ndarray:
    return np.vstack(segments)


def _bodice(rng: np.random.Generator) -> np.ndarray:
    """A front or back bodice: hem, sides, armholes, shoulders and a neckline."""
    hem = rng.uniform(0.36, 0.5) / 2
    chest = hem * rng.uniform(0.9, 1.05)
    shoulder = chest * rng.uniform(0.75, 0.9)
    length = rng.uniform(0.45, 0.6)
    armhole = length * rng.uniform(0.55, 0.7)
    neck_half = shoulder * rng.uniform(0.3, 0.5)
    neck_depth = rng.uniform(0.02, 0.12)
    slope = rng.uniform(0.01, 0.04)
    y0 = -length / 2
    top = y0 + length
    a = np.array
    return _path(
        a([[-hem, y0]]),
        _arc(a([hem, y0]), a([chest, y0 + armhole]), rng.uniform(-0.02, 0.02), 6),
        _arc(a([chest, y0 + armhole]), a([shoulder, top - slope]), rng.uniform(0.1, 0.25), 10),
        a([[shoulder, top - slope]]),
        _arc(a([neck_half, top]), a([-neck_half, top]), neck_depth / (2 * neck_half), 12),
        a([[-neck_half, top], [-shoulder, top - slope]]),
        _arc(a([-shoulder, top - slope]), a([-chest, y0 + armhole]), rng.uniform(0.1, 0.25), 10),
        _arc(a([-chest, y0 + armhole]), a([-hem, y0]), rng.uniform(-0.02, 0.02), 6),
    )


def _sleeve(rng: np.random.Generator) -> np.ndarray:
    """A set-in sleeve: a cuff, two underarm seams and a bell-shaped cap."""
    cuff = rng.uniform(0.09, 0.15)
    bicep = rng.uniform(0.17, 0.25)
    length = rng.uniform(0.2, 0.55)
    cap = rng.uniform(0.07, 0.15)
    y0 = -length / 2
    y_arm = y0 + length - cap
    a = np.array
    t = np.linspace(-1.0, 1.0, 25)[1:-1]
    crown = np.column_stack([-bicep * t, y_arm + cap * np.exp(-2.5 * t**2) - cap * np.exp(-2.5)])
    return _path(
        a([[-cuff, y0], [cuff, y0]]),
        _arc(a([cuff, y0]), a([bicep, y_arm]), rng.uniform(-0.03, 0.03), 6)[1:],
        a([[bicep, y_arm]]),
        crown,
        a([[-bicep, y_arm]]),
        _arc(a([-bicep, y_arm]), a([-cuff, y0]), rng.uniform(-0.03, 0.03), 6)[1:],
    )


def _skirt(rng: np.random.Generator) -> np.ndarray:
    """A skirt or trouser-leg panel: a narrow waist, flared sides and a curved hem."""
    waist = rng.uniform(0.1, 0.2)
    hem = waist * rng.uniform(1.25, 1.9)
    length = rng.uniform(0.3, 0.6)
    y0 = -length / 2
    a = np.array
    return _path(
        _arc(a([-hem, y0]), a([hem, y0]), rng.uniform(-0.08, 0.0), 14),
        _arc(a([hem, y0]), a([waist, y0 + length]), rng.uniform(-0.04, 0.04), 10),
        _arc(a([waist, y0 + length]), a([-waist, y0 + length]), rng.uniform(-0.06, 0.0), 10),
        _arc(a([-waist, y0 + length]), a([-hem, y0]), rng.uniform(-0.04, 0.04), 10),
    )


def _pocket(rng: np.random.Generator) -> np.ndarray:
    """A patch pocket or a placket: a rectangle with a pointed or rounded end."""
    half = rng.uniform(0.09, 0.2)
    length = rng.uniform(0.2, 0.45)
    point = rng.uniform(0.04, 0.12)
    y0 = -length / 2
    top = y0 + length
    a = np.array
    bulge = -rng.uniform(0.05, 0.2) if rng.random() < 0.5 else 0.0
    return _path(
        _arc(a([-half, y0]), a([0.0, y0 - point]), bulge, 8),
        _arc(a([0.0, y0 - point]), a([half, y0]), bulge, 8),
        a([[half, y0], [half, top], [-half, top]]),
    )


def _yoke(rng: np.random.Generator) -> np.ndarray:
    """A yoke or waistband piece: a band curved along its length, wider at one end."""
    span = rng.uniform(0.3, 0.55)
    width_left = rng.uniform(0.08, 0.16)
    width_right = width_left * rng.uniform(1.2, 1.8)
    bend = rng.uniform(0.05, 0.18)
    x = np.linspace(-span / 2, span / 2, 16)
    centre = bend * (1.0 - (2.0 * x / span) ** 2) - bend / 2
    width = np.interp(x, [x[0], x[-1]], [width_left, width_right]) / 2
    lower = np.column_stack([x, centre - width])
    upper = np.column_stack([x, centre + width])[::-1]
    return _path(lower, upper)


FAMILIES: dict[str, Callable[[np.random.Generator], np.ndarray]] = {
    "bodice": _bodice,
    "sleeve": _sleeve,
    "skirt": _skirt,
    "pocket": _pocket,
    "yoke": _yoke,
}
"""The garment families :func:`random_outline` draws from, by name."""


def random_outline(seed: int, family: str | None = None) -> Outline:
    """One garment-like outline, the same for the same ``seed`` and ``family``.

    Args:
        seed: seed of the draw.
        family: a key of :data:`FAMILIES` (default: drawn with the seed).

    Returns:
        A valid, centred outline named ``random_<family>_<seed>``, between :data:`MIN_SIDE_M` and
        :data:`MAX_SIDE_M` across, turned by a random angle within ±15° (cut pieces are not
        always square to the table's axes when they are drawn).

    Raises:
        ValueError: an unknown ``family``.
    """
    rng = np.random.default_rng([seed, 0x0A71])
    names = sorted(FAMILIES)
    name = family if family is not None else names[int(rng.integers(len(names)))]
    if name not in FAMILIES:
        raise ValueError(f"unknown outline family {name!r}; choose one of {', '.join(names)}")
    points = FAMILIES[name](rng)
    turn = np.radians(rng.uniform(-15.0, 15.0))
    c, s = np.cos(turn), np.sin(turn)
    points = points @ np.array([[c, s], [-s, c]])
    extent = np.ptp(points, axis=0)
    points = points * min(1.0, MAX_SIDE_M / float(extent.max()))
    points = points * max(1.0, MIN_SIDE_M / float(np.ptp(points, axis=0).min()))
    points = points - 0.5 * (points.min(axis=0) + points.max(axis=0))
    return Outline(points, source=f"random_outline({seed}, {name!r})", name=f"random_{name}_{seed}")
