"""AAMA / ASTM D6673 pattern files for the tests, written from the standard's conventions.

Each piece is a block inserted in model space: its cut line on layer 1 split into several
polylines (every other one drawn backwards), notches as short strokes on layer 4, the mirror line
on 6, the grain line on 7, drill holes as points on 13, ``Piece Name:`` and ``Size:`` texts; the
file states its units in a ``Units:`` text. ASTM files add a sew line on layer 84.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import ezdxf
import numpy as np
import shapely


def _arc(center, radius, start_deg, end_deg, count=12):
    angles = np.radians(np.linspace(start_deg, end_deg, count))
    return np.column_stack(
        [center[0] + radius * np.cos(angles), center[1] + radius * np.sin(angles)]
    )


def front_half(scale: float = 1.0) -> np.ndarray:
    """Half a T-shirt front in inches, cut on the fold along x = 0 (counter-clockwise).

    Hem (0, 0)-(8, 0), side seam up to the underarm (8, 13), the armhole curving in to the
    shoulder tip (6.5, 20.5), the shoulder up to the neck (3, 21), the neckline down to the centre
    front (0, 18.5) and the fold back down to the hem.
    """
    t = np.linspace(0.0, 1.0, 9)[:, None]
    underarm, control, tip = np.array([8.0, 13.0]), np.array([6.3, 15.5]), np.array([6.5, 20.5])
    armhole = (1 - t) ** 2 * underarm + 2 * (1 - t) * t * control + t**2 * tip
    angles = np.radians(np.linspace(0.0, 90.0, 10))
    neck = np.column_stack([3.0 * np.cos(angles), 21.0 - 2.5 * np.sin(angles)])
    return scale * np.vstack([[[0.0, 0.0], [8.0, 0.0]], armhole, neck])


FRONT_FOLD = np.array([[0.0, 0.0], [0.0, 18.5]])
"""The mirror line of :func:`front_half` at scale 1, inches."""


def sleeve() -> np.ndarray:
    """A sleeve in inches: a trapezoid with a rounded cap, its grain along +y."""
    cap = _arc((0.0, 6.0), 6.5, 0.0, 180.0, 16)
    return np.vstack([[[-5.0, 0.0], [5.0, 0.0]], [[6.5, 6.0]], cap[1:-1], [[-6.5, 6.0]]])


@dataclass
class Piece:
    """One piece of a test pattern, in the file's units."""

    name: str
    boundary: np.ndarray
    size: str | None = None
    block: str | None = None
    insert_at: tuple[float, float] = (0.0, 0.0)
    rotation_deg: float = 0.0
    splits: int = 4
    gap: float = 0.0  # open one joint by this much
    mirror: np.ndarray | None = None
    grain: np.ndarray | None = None
    notches: list[float] = field(default_factory=list)  # fractions along the boundary
    drill_holes: list[tuple[float, float]] = field(default_factory=list)
    extra_boundary: np.ndarray | None = None  # a second cut line (malformed)
    drill_as_circles: bool = False
    with_boundary: bool = True
    as_lines: bool = False  # the cut line as LINE entities instead of polylines


def along(boundary: np.ndarray, fraction: float) -> np.ndarray:
    """The point a fraction of the way along the closed boundary."""
    ring = shapely.Polygon(boundary).exterior
    point = ring.interpolate(fraction, normalized=True)
    return np.array([point.x, point.y])


def write_pattern(
    path: Path,
    pieces: list[Piece],
    units_text: str | None = "ENGLISH",
    insunits: int | None = None,
    astm: bool = False,
    missing_block: str | None = None,
    version: str = "R2000",
) -> Path:
    """Write ``pieces`` as an AAMA (or, with ``astm``, ASTM) DXF file and return its path.

    ``version="R12"`` writes the cut lines as the old 2-D POLYLINE entities.
    """
    document = ezdxf.new(version)
    if insunits is not None:
        document.header["$INSUNITS"] = insunits
    else:
        document.header["$INSUNITS"] = 0
    model = document.modelspace()
    if units_text is not None:
        model.add_text(f"Units: {units_text}", dxfattribs={"layer": "1"})
    model.add_text("Style Name: TEST-TEE", dxfattribs={"layer": "1"})
    for k, piece in enumerate(pieces):
        name = piece.block or f"{piece.name}_{piece.size or k}"
        block = document.blocks.new(name)
        if piece.with_boundary:
            _add_cut_line(block, piece, old=version == "R12")
        if piece.extra_boundary is not None:
            block.add_lwpolyline(
                piece.extra_boundary.tolist(), close=True, dxfattribs={"layer": "1"}
            )
        centroid = shapely.Polygon(piece.boundary).centroid
        for fraction in piece.notches:
            on = along(piece.boundary, fraction)
            inward = np.array([centroid.x, centroid.y]) - on
            stroke = on + 0.25 * inward / np.linalg.norm(inward)
            block.add_line(tuple(stroke), tuple(on), dxfattribs={"layer": "4"})
        if piece.mirror is not None:
            block.add_line(*map(tuple, piece.mirror), dxfattribs={"layer": "6"})
        if piece.grain is not None:
            block.add_line(*map(tuple, piece.grain), dxfattribs={"layer": "7"})
        for hole in piece.drill_holes:
            if piece.drill_as_circles:
                block.add_circle(hole, 0.0625, dxfattribs={"layer": "13"})
            else:
                block.add_point(hole, dxfattribs={"layer": "13"})
        if astm:
            inner = shapely.Polygon(piece.boundary).buffer(-0.375).exterior.coords
            block.add_lwpolyline(list(inner), dxfattribs={"layer": "84"})
        block.add_text(f"Piece Name: {piece.name}", dxfattribs={"layer": "1"})
        if piece.size is not None:
            block.add_text(f"Size: {piece.size}", dxfattribs={"layer": "1"})
        block.add_text("Quantity: 1", dxfattribs={"layer": "1"})
        model.add_blockref(name, piece.insert_at, dxfattribs={"rotation": piece.rotation_deg})
    if missing_block is not None:
        model.add_blockref(missing_block, (0.0, 0.0))
    document.saveas(path)
    return path


def _add_cut_line(block, piece: Piece, old: bool = False) -> None:
    points = np.vstack([piece.boundary, piece.boundary[:1]])
    cuts = np.linspace(0, len(points) - 1, piece.splits + 1).round().astype(int)
    for k in range(piece.splits):
        segment = points[cuts[k] : cuts[k + 1] + 1].copy()
        if k == 0 and piece.gap > 0:  # pull its end back: a gap before the next segment
            step = segment[-1] - segment[-2]
            segment[-1] -= piece.gap * step / np.linalg.norm(step)
        if k % 2:
            segment = segment[::-1]
        if piece.as_lines:
            for a, b in zip(segment[:-1], segment[1:], strict=True):
                block.add_line(tuple(a), tuple(b), dxfattribs={"layer": "1"})
        elif old:
            block.add_polyline2d(segment.tolist(), dxfattribs={"layer": "1"})
        else:
            block.add_lwpolyline(segment.tolist(), dxfattribs={"layer": "1"})


def tee_pattern(path: Path, sizes=(("S", 0.94), ("M", 1.0), ("L", 1.06)), **options) -> Path:
    """A graded T-shirt pattern: FRONT (on the fold) and SLEEVE in three sizes, in inches."""
    pieces = []
    for k, (size, scale) in enumerate(sizes):
        half = front_half(scale)
        pieces.append(
            Piece(
                "FRONT",
                half,
                size=size,
                insert_at=(30.0 * k, 0.0),
                mirror=FRONT_FOLD * scale,
                grain=np.array([[4.0, 4.0], [4.0, 14.0]]) * scale,
                notches=[0.1, 0.3, 0.55],
                drill_holes=[(4.0 * scale, 10.0 * scale)],
            )
        )
        pieces.append(
            Piece(
                "SLEEVE",
                sleeve() * scale,
                size=size,
                insert_at=(30.0 * k, 40.0),
                rotation_deg=30.0,
                grain=np.array([[0.0, 2.0], [0.0, 9.0]]) * scale,
                notches=[0.35, 0.65],
            )
        )
    return write_pattern(path, pieces, **options)
