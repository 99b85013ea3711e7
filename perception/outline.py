"""Panel outlines: read a closed CAD outline from DXF or JSON, and write one to DXF.

An :class:`Outline` is the closed boundary polygon of a fabric panel in metres, in the CAD file's
own coordinates, with optional named keypoints. :mod:`perception.template` meshes it.

Supported inputs:

* DXF: the closed ``LWPOLYLINE``, ``POLYLINE``, ``SPLINE``, ``CIRCLE`` or ``ELLIPSE`` of largest
  area (optionally on one layer). Arcs (polyline bulges) and splines are flattened to a chordal
  deviation of ``flatten_tolerance_m``. Units come from the ``$INSUNITS`` header or the ``units``
  argument.
* JSON: either a bare list of ``[x, y]`` points, or an object
  ``{"units": "mm", "outline": [[x, y], ...], "keypoints": {"name": [x, y], ...}}``.

Keypoints may also come from a sidecar ``<stem>.keypoints.json`` beside the outline file:
``{"units": "mm", "keypoints": {"neckline": [0, 470], ...}}``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
"""Metres per unit for the units an outline may be given in."""

_DXF_INSUNITS = {1: "in", 2: "ft", 4: "mm", 5: "cm", 6: "m"}
_DXF_CLOSED_TYPES = ("LWPOLYLINE", "POLYLINE", "SPLINE", "CIRCLE", "ELLIPSE")


class OutlineError(ValueError):
    """An outline file cannot be used; the message names the file and the problem."""

    def __init__(self, source: str | Path, problem: str) -> None:
        super().__init__(f"{source}: {problem}")
        self.source = str(source)
        self.problem = problem


@dataclass(frozen=True)
class Outline:
    """A closed panel outline in metres.

    Attributes:
        points: (M, 2) polygon vertices, counter-clockwise, without repeating the first point.
        keypoints: named positions (2,) in the same frame, metres.
        source: where the outline came from, for messages.
    """

    points: np.ndarray
    keypoints: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = "<memory>"

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 2:
            raise OutlineError(self.source, f"outline must be (M, 2) points, got {points.shape}")
        if len(points) > 1 and np.allclose(points[0], points[-1]):
            points = points[:-1]
        if len(points) < 3:
            raise OutlineError(self.source, f"outline needs at least 3 points, got {len(points)}")
        if not np.all(np.isfinite(points)):
            raise OutlineError(self.source, "outline has non-finite coordinates")
        polygon = shapely.Polygon(points)
        if not polygon.is_valid:
            reason = shapely.is_valid_reason(polygon)
            raise OutlineError(
                self.source, f"outline is self-intersecting or degenerate ({reason})"
            )
        if polygon.area <= 0.0:
            raise OutlineError(self.source, "outline encloses no area")
        if not polygon.exterior.is_ccw:
            points = points[::-1].copy()
        keypoints = {k: np.asarray(v, dtype=float).reshape(2) for k, v in self.keypoints.items()}
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "keypoints", keypoints)

    @property
    def polygon(self) -> shapely.Polygon:
        """The outline as a shapely polygon."""
        return shapely.Polygon(self.points)

    @property
    def area(self) -> float:
        """Enclosed area in m²."""
        return float(self.polygon.area)

    @property
    def centroid(self) -> np.ndarray:
        """Area centroid (2,) in metres."""
        c = self.polygon.centroid
        return np.array([c.x, c.y])

    def transformed(self, scale: float = 1.0, offset: np.ndarray | None = None) -> Outline:
        """The outline and its keypoints as ``scale * (p + offset)``."""
        shift = np.zeros(2) if offset is None else np.asarray(offset, dtype=float)
        return Outline(
            scale * (self.points + shift),
            {k: scale * (v + shift) for k, v in self.keypoints.items()},
            self.source,
        )

    def corners(self, min_turn_deg: float = 30.0) -> np.ndarray:
        """Indices of high-curvature outline vertices (turning angle above ``min_turn_deg``)."""
        incoming = self.points - np.roll(self.points, 1, axis=0)
        outgoing = np.roll(self.points, -1, axis=0) - self.points
        turn = np.arctan2(
            incoming[:, 0] * outgoing[:, 1] - incoming[:, 1] * outgoing[:, 0],
            np.einsum("ij,ij->i", incoming, outgoing),
        )
        return np.flatnonzero(np.abs(np.degrees(turn)) > min_turn_deg)


def _unit_scale(source: str | Path, units: str) -> float:
    if units not in UNIT_SCALE:
        raise OutlineError(source, f"unknown units {units!r}; use one of {sorted(UNIT_SCALE)}")
    return UNIT_SCALE[units]


def read_outline(
    path: str | Path,
    units: str | None = None,
    layer: str | None = None,
    keypoints_path: str | Path | None = None,
    flatten_tolerance_m: float = 2e-4,
) -> Outline:
    """Read a closed panel outline from a DXF or JSON file.

    Args:
        path: the ``.dxf`` or ``.json`` file.
        units: units of the file's coordinates (``m``, ``cm``, ``mm``, ``in``, ``ft``); overrides
            the file's own declaration, and is required where the file declares none.
        layer: DXF only: take the outline from this layer.
        keypoints_path: a keypoints JSON; by default ``<stem>.keypoints.json`` beside ``path``
            is used when it exists.
        flatten_tolerance_m: chordal deviation for flattening arcs and splines, metres.

    Returns:
        The outline in metres.

    Raises:
        FileNotFoundError: the file does not exist.
        OutlineError: the file cannot be parsed, declares unknown units, has no closed outline,
            or its outline is self-intersecting.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: outline file not found")
    suffix = path.suffix.lower()
    if suffix == ".dxf":
        outline = _read_dxf(path, units, layer, flatten_tolerance_m)
    elif suffix == ".json":
        outline = _read_json(path, units)
    else:
        raise OutlineError(path, f"unsupported outline format {suffix!r}; use .dxf or .json")
    sidecar = Path(keypoints_path) if keypoints_path else path.with_suffix(".keypoints.json")
    if keypoints_path and not sidecar.is_file():
        raise FileNotFoundError(f"{sidecar}: keypoints file not found")
    if sidecar.is_file():
        outline = Outline(outline.points, read_keypoints(sidecar, units), outline.source)
    return outline


def read_keypoints(path: str | Path, units: str | None = None) -> dict[str, np.ndarray]:
    """Read named keypoints (metres) from ``{"units": ..., "keypoints": {name: [x, y]}}``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise OutlineError(path, f"invalid JSON ({error})") from error
    if not isinstance(data, dict) or not isinstance(data.get("keypoints"), dict):
        raise OutlineError(
            path, 'keypoints file must be {"units": ..., "keypoints": {name: [x, y]}}'
        )
    scale = _unit_scale(path, units or data.get("units", "m"))
    keypoints = {}
    for name, xy in data["keypoints"].items():
        value = np.asarray(xy, dtype=float)
        if value.shape != (2,):
            raise OutlineError(path, f"keypoint {name!r} must be [x, y], got {xy!r}")
        keypoints[str(name)] = scale * value
    return keypoints


def _read_json(path: Path, units: str | None) -> Outline:
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise OutlineError(path, f"invalid JSON ({error})") from error
    if isinstance(data, list):
        data = {"outline": data}
    if not isinstance(data, dict) or "outline" not in data:
        raise OutlineError(path, 'expected a list of [x, y] points or {"outline": [[x, y], ...]}')
    if units is None and "units" not in data:
        raise OutlineError(path, 'no units: add "units": "mm" (or m, cm, in, ft) or pass units')
    scale = _unit_scale(path, units or data["units"])
    try:
        points = np.asarray(data["outline"], dtype=float)
    except (TypeError, ValueError) as error:
        raise OutlineError(path, f"outline points must be numbers ({error})") from error
    keypoints = {
        k: scale * np.asarray(v, dtype=float) for k, v in data.get("keypoints", {}).items()
    }
    return Outline(scale * points, keypoints, str(path))


def _read_dxf(path: Path, units: str | None, layer: str | None, tolerance_m: float) -> Outline:
    import ezdxf
    from ezdxf import path as dxf_path

    try:
        document = ezdxf.readfile(path)
    except (OSError, ezdxf.DXFStructureError) as error:
        raise OutlineError(path, f"not a readable DXF file ({error})") from error
    if units is None:
        code = int(document.header.get("$INSUNITS", 0))
        if code not in _DXF_INSUNITS:
            raise OutlineError(
                path,
                f"unknown units ($INSUNITS={code}); pass units='mm' (or m, cm, in, ft)",
            )
        units = _DXF_INSUNITS[code]
    scale = _unit_scale(path, units)

    candidates = []
    open_count = 0
    for entity in document.modelspace().query(" ".join(_DXF_CLOSED_TYPES)):
        if layer is not None and entity.dxf.layer != layer:
            continue
        outline_path = dxf_path.make_path(entity)
        vertices = np.array([(v.x, v.y) for v in outline_path.flattening(tolerance_m / scale)])
        if len(vertices) < 3:
            continue
        closed = _entity_is_closed(entity) or np.allclose(vertices[0], vertices[-1])
        if not closed:
            open_count += 1
            continue
        candidates.append(vertices)
    where = f" on layer {layer!r}" if layer is not None else ""
    if not candidates:
        if open_count:
            raise OutlineError(
                path, f"outline is open: {open_count} polyline(s){where}, none closed"
            )
        raise OutlineError(
            path, f"no closed outline{where} (expected {', '.join(_DXF_CLOSED_TYPES)})"
        )
    largest = max(candidates, key=lambda v: abs(shapely.Polygon(v).area) if len(v) > 2 else 0.0)
    return Outline(scale * largest, {}, str(path))


def _entity_is_closed(entity) -> bool:
    kind = entity.dxftype()
    if kind in ("CIRCLE", "ELLIPSE"):
        return True
    if kind == "LWPOLYLINE":
        return bool(entity.closed)
    if kind == "POLYLINE":
        return bool(entity.is_closed)
    if kind == "SPLINE":
        return bool(entity.closed)
    return False


def write_outline_dxf(
    path: str | Path,
    points: np.ndarray,
    units: str = "mm",
    bulges: np.ndarray | None = None,
) -> None:
    """Write a closed outline as one ``LWPOLYLINE`` in a DXF file.

    Args:
        path: the file to write.
        points: (M, 2) outline vertices in metres.
        units: the drawing units to write the coordinates in (sets ``$INSUNITS``).
        bulges: optional (M,) DXF bulges: segment i from vertex i to i+1 is an arc with
            ``bulge = tan(angle / 4)``, positive counter-clockwise.
    """
    import ezdxf

    scale = _unit_scale(path, units)
    inverse_units = {v: k for k, v in _DXF_INSUNITS.items()}
    document = ezdxf.new("R2010")
    document.header["$INSUNITS"] = inverse_units[units]
    coords = np.asarray(points, dtype=float) / scale
    bulge = np.zeros(len(coords)) if bulges is None else np.asarray(bulges, dtype=float)
    document.modelspace().add_lwpolyline(
        [(x, y, b) for (x, y), b in zip(coords, bulge, strict=True)], format="xyb", close=True
    )
    document.saveas(path)
