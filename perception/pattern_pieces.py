"""Pattern pieces from garment CAD: DXF files in the AAMA / ASTM D6673 conventions.

Pattern CAD systems (Gerber AccuMark, Lectra Modaris, Optitex, CLO, Valentina/Seamly2D) exchange
patterns as DXF files that follow the AAMA / ASTM D6673 layer conventions:

* each piece is a BLOCK, placed in model space by an INSERT (its transform applies);
* layer ``1`` holds the piece's boundary (cut line), often drawn as several polylines or lines
  that meet end to end; they are chained into one closed outline, bridging endpoints that nearly
  meet (within ``join_tolerance_m``; the largest gap bridged is reported);
* layer ``4`` holds notches (a short line from the boundary, or a point), ``6`` the mirror line
  of a piece cut on the fold, ``7`` the grain line, ``8`` internal lines, ``13`` drill holes
  (points or small circles);
  ASTM files may add ``84`` / ``85`` (sew line and its curve points), which are not the boundary;
* the piece's text carries ``Piece Name: ...`` and ``Size: ...`` (or the insert's attributes
  ``PIECE_NAME`` and ``SIZE``); a graded file holds every piece in every size, one block each;
* the file's text states the units: ``Units: ENGLISH`` is inches, ``Units: METRIC`` is
  millimetres unless the header's ``$INSUNITS`` names another metric unit (cm or m), and
  ``INCH``, ``MM`` or ``CM`` (spelt out or not) are what they say; without
  that text ``$INSUNITS`` decides; an explicit ``units`` overrides both.

:func:`read_pattern` returns every :class:`PatternPiece`; :func:`select_piece` picks one by name
and size, with one-line errors that list what the file holds. :meth:`PatternPiece.outline` turns a
piece into the :class:`~perception.outline.Outline` a template is meshed from: unfolded across its
mirror line into the whole cut panel (by default), turned so that its grain line points along +y
(the template's "up", the neckline direction of the shipped panel), with its notches as keypoints
``notch_0``, ``notch_1``, ... counter-clockwise along the outline.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import shapely
from shapely import affinity

from perception.panel_outline import UNIT_SCALE, Outline, OutlineError

BOUNDARY_LAYER = "1"
NOTCH_LAYER = "4"
MIRROR_LAYER = "6"
GRAIN_LAYER = "7"
DRILL_LAYER = "13"
DEFAULT_JOIN_TOLERANCE_M = 5e-4
"""Largest gap between boundary segments that chaining bridges, m."""

_INSUNITS = {1: "in", 2: "ft", 4: "mm", 5: "cm", 6: "m"}
_METRIC = ("mm", "cm", "m")
_UNIT_WORDS = {  # what exporters write besides ENGLISH and METRIC
    "english": "in",
    "inch": "in",
    "inches": "in",
    "mm": "mm",
    "millimeter": "mm",
    "millimeters": "mm",
    "millimetre": "mm",
    "millimetres": "mm",
    "cm": "cm",
    "centimeter": "cm",
    "centimeters": "cm",
    "centimetre": "cm",
    "centimetres": "cm",
}
_FOLD_WELD_M = 1e-6  # halves this close along the mirror line are one panel
_GEOMETRY = "LINE LWPOLYLINE POLYLINE ARC SPLINE CIRCLE ELLIPSE"
_FIELD = re.compile(r"^\s*([A-Za-z ]+?)\s*:\s*(.*?)\s*$")


@dataclass(frozen=True)
class PatternPiece:
    """One piece of a garment pattern in one size, in metres, in model-space coordinates.

    Attributes:
        name: the piece's name (its ``Piece Name:`` text, else its block's name).
        size: its size (its ``Size:`` text), or None.
        boundary: (M, 2) closed boundary polygon, counter-clockwise, first point not repeated;
            half of the cut panel when the piece has a mirror line.
        mirror: (2, 2) the ends of the mirror (fold) line, or None.
        grain: (2, 2) the grain line from its first to its second point, or None.
        notches: (K, 2) notch positions on the boundary.
        drill_holes: (D, 2) drill hole positions.
        gap_m: the largest gap between boundary segments that chaining bridged, m.
        block: the DXF block the piece came from (for messages).
        source: the file, for messages.
    """

    name: str
    size: str | None
    boundary: np.ndarray
    mirror: np.ndarray | None
    grain: np.ndarray | None
    notches: np.ndarray
    drill_holes: np.ndarray
    gap_m: float
    block: str
    source: str

    @property
    def label(self) -> str:
        """``name`` or ``name (size)``, for messages."""
        return self.name if self.size is None else f"{self.name} ({self.size})"

    @property
    def area(self) -> float:
        """Area enclosed by the boundary, m²."""
        return float(shapely.Polygon(self.boundary).area)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(min x, min y, max x, max y)`` of the boundary, m."""
        low, high = self.boundary.min(axis=0), self.boundary.max(axis=0)
        return float(low[0]), float(low[1]), float(high[0]), float(high[1])

    def unfolded(self) -> PatternPiece:
        """The whole cut panel: the boundary and its notches mirrored across the mirror line.

        A piece without a mirror line is returned as it is.

        Raises:
            OutlineError: the mirror line does not lie on the boundary, so the two halves do not
                join into one panel.
        """
        if self.mirror is None:
            return self
        half = shapely.Polygon(self.boundary)
        mirrored = _reflect(half, self.mirror)
        whole = shapely.union(half, mirrored).buffer(0)
        if not isinstance(whole, shapely.Polygon):
            # a mirror line a rounding error off the boundary leaves a hairline between halves
            grow = {"distance": _FOLD_WELD_M, "join_style": "mitre"}
            whole = shapely.union(half.buffer(**grow), mirrored.buffer(**grow))
            whole = whole.buffer(-_FOLD_WELD_M, join_style="mitre")
        if not isinstance(whole, shapely.Polygon) or whole.area < 1.999 * half.area:
            raise OutlineError(
                self.source,
                f"piece {self.label}: its mirror line does not run along its boundary, so the "
                "two halves do not join into one panel",
            )
        boundary = _ccw(np.asarray(whole.simplify(0.0).exterior.coords)[:-1])
        notches = np.vstack([self.notches, _reflect_points(self.notches, self.mirror)])
        holes = np.vstack([self.drill_holes, _reflect_points(self.drill_holes, self.mirror)])
        return replace(
            self,
            boundary=boundary,
            mirror=None,
            notches=_distinct(notches),
            drill_holes=_distinct(holes),
        )

    def outline(
        self, unfold: bool = True, keypoints: dict[str, np.ndarray] | None = None
    ) -> Outline:
        """The piece as a template outline: unfolded, grain along +y, notches as keypoints.

        Args:
            unfold: mirror a piece cut on the fold into the whole panel (else keep the half).
            keypoints: more named keypoints in the file's model coordinates, metres.
        """
        piece = self.unfolded() if unfold else self
        points, notches = piece.boundary, piece.notches
        names = list(keypoints or {})
        extra = np.asarray([keypoints[n] for n in names], dtype=float).reshape(-1, 2)
        if piece.grain is not None:
            direction = piece.grain[1] - piece.grain[0]
            turn = np.pi / 2.0 - np.arctan2(direction[1], direction[0])
            c, s = np.cos(turn), np.sin(turn)
            rotation = np.array([[c, -s], [s, c]])
            points, notches = points @ rotation.T, notches @ rotation.T
            extra = extra @ rotation.T
        ring = shapely.Polygon(points).exterior
        order = np.argsort([ring.project(shapely.Point(p)) for p in notches])
        named = {f"notch_{k}": notches[i] for k, i in enumerate(order)}
        named.update(zip(names, extra, strict=True))
        stem = Path(self.source).stem
        name = "_".join(part for part in (stem, self.name, self.size) if part)
        return Outline(points, named, f"{self.source} [{piece.label}]", re.sub(r"\s+", "-", name))


def pieces_in(path: str | Path, units: str | None = None) -> list[PatternPiece]:
    """:func:`read_pattern`, but an empty list for a DXF file that holds no pattern pieces."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pattern file not found")
    document = _read_document(path)
    return pieces_of(document, path, units) if has_pieces(document) else []


def has_pieces(document) -> bool:
    """Whether an ezdxf document holds pattern pieces: inserted blocks with a layer-1 boundary."""
    return any(
        insert.dxf.name in document.blocks and _has_boundary(document.blocks.get(insert.dxf.name))
        for insert in document.modelspace().query("INSERT")
    )


def read_pattern(
    path: str | Path,
    units: str | None = None,
    join_tolerance_m: float = DEFAULT_JOIN_TOLERANCE_M,
    flatten_tolerance_m: float = 2e-4,
) -> list[PatternPiece]:
    """Every pattern piece of an AAMA / ASTM DXF file, in the order of their inserts.

    Args:
        path: the ``.dxf`` file.
        units: the units of its coordinates (``m``, ``cm``, ``mm``, ``in``, ``ft``), overriding
            what the file states.
        join_tolerance_m: the largest gap between boundary segments that is bridged, m.
        flatten_tolerance_m: chordal deviation for flattening arcs and splines, m.

    Raises:
        FileNotFoundError: the file does not exist.
        OutlineError: the file is not readable, states no or unknown units, references a block it
            does not define, or a piece has no boundary, a gap in it larger than the tolerance,
            or several boundaries; the message names the piece and the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pattern file not found")
    return pieces_of(_read_document(path), path, units, join_tolerance_m, flatten_tolerance_m)


def pieces_of(
    document,
    path: str | Path,
    units: str | None = None,
    join_tolerance_m: float = DEFAULT_JOIN_TOLERANCE_M,
    flatten_tolerance_m: float = 2e-4,
) -> list[PatternPiece]:
    """:func:`read_pattern` of an already opened ezdxf document read from ``path``."""
    if units is not None and units not in UNIT_SCALE:
        raise OutlineError(path, f"unknown units {units!r}; use one of {sorted(UNIT_SCALE)}")
    scale = UNIT_SCALE[units] if units is not None else _file_scale(document, path)
    pieces = []
    for insert in document.modelspace().query("INSERT"):
        name = insert.dxf.name
        if name not in document.blocks:
            raise OutlineError(path, f"an insert references block {name!r}, which is not defined")
        block = document.blocks.get(name)
        if not _has_boundary(block):
            named = _fields(_texts(block)).get("piece name")
            if named is not None:
                raise OutlineError(path, f"piece {named} has no boundary on layer {BOUNDARY_LAYER}")
            continue  # not a piece (a title block, a logo)
        pieces.append(
            _piece(insert, scale, join_tolerance_m, flatten_tolerance_m / scale, str(path))
        )
    if not pieces:
        raise OutlineError(path, "no pattern piece: no inserted block has a boundary on layer 1")
    return pieces


def select_piece(
    pieces: list[PatternPiece], name: str | None = None, size: str | None = None
) -> PatternPiece:
    """The piece called ``name`` in ``size``; either may be left out where it is unambiguous.

    A piece placed more than once in one size (a left and a right sleeve) is its first insert.

    Raises:
        OutlineError: no such piece or size, or the choice is ambiguous; the message lists the
            pieces and sizes the file holds.
    """
    source = pieces[0].source
    matching = [p for p in pieces if name is None or p.name.casefold() == name.casefold()]
    if not matching:
        raise OutlineError(source, f"no piece {name!r}; the file holds {describe(pieces)}")
    names = {p.name for p in matching}
    if len(names) > 1:
        raise OutlineError(
            source, f"{len(names)} pieces, choose one with --piece: {describe(pieces)}"
        )
    sized = [p for p in matching if size is None or (p.size or "").casefold() == size.casefold()]
    (label,) = names
    if not sized:
        raise OutlineError(source, f"piece {label!r} has no size {size!r}: {describe(matching)}")
    if len({p.size for p in sized}) > 1:
        raise OutlineError(
            source,
            f"piece {label!r} comes in several sizes, choose one with --size: {describe(matching)}",
        )
    return sized[0]


def describe(pieces: list[PatternPiece]) -> str:
    """``FRONT (S, M, L), BACK (M)``: the pieces' names with their sizes."""
    sizes: dict[str, list[str]] = {}
    for piece in pieces:
        sizes.setdefault(piece.name, [])
        if piece.size is not None:
            sizes[piece.name].append(piece.size)
    return ", ".join(f"{n} ({', '.join(s)})" if s else n for n, s in sizes.items())


def _read_document(path: Path):
    import ezdxf

    try:
        return ezdxf.readfile(path)
    except (OSError, ezdxf.DXFStructureError) as error:
        raise OutlineError(path, f"not a readable DXF file ({error})") from error


def _has_boundary(block) -> bool:
    return any(e.dxf.layer == BOUNDARY_LAYER for e in block.query(_GEOMETRY))


def _texts(entities) -> list[str]:
    texts = []
    for entity in entities:
        kind = entity.dxftype()
        if kind == "TEXT":
            texts.append(entity.dxf.text)
        elif kind == "MTEXT":
            texts.extend(entity.plain_text().splitlines())
    return texts


def _fields(texts: list[str]) -> dict[str, str]:
    fields = {}
    for text in texts:
        match = _FIELD.match(text)
        if match and match.group(2):
            fields.setdefault(match.group(1).strip().casefold(), match.group(2))
    return fields


def _file_scale(document, path: Path) -> float:
    """Metres per drawing unit from the file's ``Units:`` text, else its ``$INSUNITS``."""
    texts = _texts(document.modelspace())
    for block in document.blocks:
        texts += _texts(block)
    stated = _fields(texts).get("units")
    header = _INSUNITS.get(int(document.header.get("$INSUNITS", 0)))
    if stated is not None:
        word = stated.strip().casefold()
        if word == "metric":
            return UNIT_SCALE[header if header in _METRIC else "mm"]
        if word in _UNIT_WORDS:
            return UNIT_SCALE[_UNIT_WORDS[word]]
        raise OutlineError(
            path, f"unknown units {stated!r} in the file's text (expected ENGLISH or METRIC)"
        )
    if header is None:
        raise OutlineError(
            path,
            "no units: the file has no 'Units:' text and no $INSUNITS; pass units "
            "(--units mm, cm, m, in or ft)",
        )
    return UNIT_SCALE[header]


def _piece(insert, scale: float, join_tolerance_m: float, flatten: float, source: str):
    from ezdxf import path as dxf_path

    block_name = insert.dxf.name
    # the piece's texts, and the insert's attributes (PIECE_NAME, SIZE) where an exporter uses them
    attributes = [f"{a.dxf.tag.replace('_', ' ')}: {a.dxf.text}" for a in insert.attribs]
    fields = _fields(_texts(insert.virtual_entities()) + attributes)
    name = fields.get("piece name", block_name)
    size = fields.get("size")
    label = name if size is None else f"{name} ({size})"
    segments, notch_lines, points = [], [], {NOTCH_LAYER: [], DRILL_LAYER: []}
    mirror = grain = None
    for entity in insert.virtual_entities():
        layer, kind = entity.dxf.layer, entity.dxftype()
        if kind == "POINT" and layer in points:
            points[layer].append(scale * np.asarray(entity.dxf.location)[:2])
            continue
        if kind not in _GEOMETRY.split():
            continue
        flat = dxf_path.make_path(entity).flattening(flatten)
        vertices = scale * np.array([(v.x, v.y) for v in flat])
        if layer == BOUNDARY_LAYER:
            segments.append(vertices)
        elif layer == NOTCH_LAYER:
            notch_lines.append(vertices[[0, -1]])
        elif layer == MIRROR_LAYER:
            mirror = vertices[[0, -1]]
        elif layer == GRAIN_LAYER:
            grain = vertices[[0, -1]]
        elif layer == DRILL_LAYER and kind in ("CIRCLE", "ELLIPSE"):
            points[DRILL_LAYER].append(scale * np.asarray(entity.dxf.center)[:2])
    boundary, gap = _chain(segments, join_tolerance_m, f"piece {label}", source)
    ring = shapely.Polygon(boundary).exterior
    notches = list(points[NOTCH_LAYER])
    for line in notch_lines:  # the end of a notch's stroke that lies on the boundary
        notches.append(min(line, key=lambda p: ring.distance(shapely.Point(p))))
    notches = [_on_ring(ring, p) for p in notches]
    return PatternPiece(
        name=name,
        size=size,
        boundary=boundary,
        mirror=mirror,
        grain=grain,
        notches=np.asarray(notches, dtype=float).reshape(-1, 2),
        drill_holes=np.asarray(points[DRILL_LAYER], dtype=float).reshape(-1, 2),
        gap_m=gap,
        block=block_name,
        source=source,
    )


def _chain(
    segments: list[np.ndarray], tolerance: float, what: str, source: str
) -> tuple[np.ndarray, float]:
    """Join polylines end to end into one closed ring; returns it and the largest gap bridged."""
    rest = [s for s in segments if len(s) >= 2]
    if not rest:
        raise OutlineError(source, f"{what} has no boundary on layer {BOUNDARY_LAYER}")
    rest.sort(key=lambda s: -float(np.linalg.norm(np.diff(s, axis=0), axis=1).sum()))
    rings = []
    while rest:
        rings.append(_close_one(rest, tolerance, what, source))
    if len(rings) > 1:
        raise OutlineError(
            source,
            f"{what} has {len(rings)} separate boundaries on layer {BOUNDARY_LAYER} "
            "(overlapping or duplicated cut lines)",
        )
    points, largest = rings[0]
    polygon = shapely.Polygon(points)
    if not polygon.is_valid or polygon.area <= 0.0:
        raise OutlineError(
            source, f"{what}: its boundary crosses itself ({shapely.is_valid_reason(polygon)})"
        )
    return _ccw(points), largest


def _close_one(
    rest: list[np.ndarray], tolerance: float, what: str, source: str
) -> tuple[np.ndarray, float]:
    """Chain polylines taken from ``rest`` onto its first until the chain closes."""
    chain, largest = [rest.pop(0)], 0.0
    while True:
        start, end = chain[0][0], chain[-1][-1]
        closing = float(np.linalg.norm(end - start))
        best, best_gap, flip = None, np.inf, False
        for k, segment in enumerate(rest):
            for reverse, point in ((False, segment[0]), (True, segment[-1])):
                gap = float(np.linalg.norm(point - end))
                if gap < best_gap:
                    best, best_gap, flip = k, gap, reverse
        if closing <= tolerance and (best is None or closing <= best_gap):
            break
        if best is None or best_gap > tolerance:
            gap = closing if best is None else min(best_gap, closing)
            raise OutlineError(
                source,
                f"{what}: its boundary has a gap of {1000 * gap:.2f} mm at "
                f"({end[0]:.4f}, {end[1]:.4f}) m (tolerance {1000 * tolerance:.2f} mm)",
            )
        segment = rest.pop(best)
        chain.append(segment[::-1] if flip else segment)
        largest = max(largest, best_gap)
    points = np.vstack([chain[0]] + [s[1:] for s in chain[1:]])
    if len(points) > 1 and np.linalg.norm(points[-1] - points[0]) <= tolerance:
        points = points[:-1]
    return points, max(largest, closing)


def _ccw(points: np.ndarray) -> np.ndarray:
    return points if shapely.Polygon(points).exterior.is_ccw else points[::-1].copy()


def _on_ring(ring, point: np.ndarray) -> np.ndarray:
    nearest = ring.interpolate(ring.project(shapely.Point(point)))
    return np.array([nearest.x, nearest.y])


def _reflection(line: np.ndarray) -> list[float]:
    """The affine matrix (shapely's order) of the reflection across ``line``."""
    (x0, y0), (x1, y1) = line
    dx, dy = x1 - x0, y1 - y0
    norm = dx * dx + dy * dy
    a, b = (dx * dx - dy * dy) / norm, 2.0 * dx * dy / norm
    # reflect about the line through (x0, y0): p' = R (p - p0) + p0 with R = [[a, b], [b, -a]]
    return [a, b, b, -a, x0 - a * x0 - b * y0, y0 - b * x0 + a * y0]


def _reflect(geometry, line: np.ndarray):
    return affinity.affine_transform(geometry, _reflection(line))


def _reflect_points(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    a, b, _, _, tx, ty = _reflection(line)
    matrix = np.array([[a, b], [b, -a]])
    return points @ matrix.T + np.array([tx, ty])


def _distinct(points: np.ndarray, tolerance: float = 1e-6) -> np.ndarray:
    """The points without repeats (a notch on the mirror line is its own mirror image)."""
    kept: list[np.ndarray] = []
    for point in points:
        if all(np.linalg.norm(point - k) > tolerance for k in kept):
            kept.append(point)
    return np.asarray(kept, dtype=float).reshape(-1, 2)
