"""Panel outlines: read a closed CAD outline from DXF or JSON, and write one to DXF.

An :class:`Outline` is the closed boundary polygon of a fabric panel in metres, in the CAD file's
own coordinates, with optional named keypoints. :mod:`perception.template` meshes it.

Supported inputs:

* DXF in the AAMA / ASTM D6673 conventions of garment CAD systems (pattern pieces as inserted
  blocks): one piece, chosen by name and size, read by :mod:`perception.pattern_pieces`;
* any other DXF: the closed ``LWPOLYLINE``, ``POLYLINE``, ``SPLINE``, ``CIRCLE`` or ``ELLIPSE`` of
  largest area (optionally on one layer). Arcs (polyline bulges) and splines are flattened to a
  chordal deviation of ``flatten_tolerance_m``. Units come from the ``$INSUNITS`` header or the
  ``units`` argument.
* JSON: either a bare list of ``[x, y]`` points, or an object
  ``{"units": "mm", "outline": [[x, y], ...], "keypoints": {"name": [x, y], ...}}``.

Keypoints may also come from a sidecar ``<stem>.keypoints.json`` beside the outline file:
``{"units": "mm", "keypoints": {"neckline": [0, 470], ...}}``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import shapely

from perception.panel_outline import UNIT_SCALE, Outline, OutlineError
from perception.pattern_pieces import has_pieces, pieces_of, select_piece

__all__ = [
    "UNIT_SCALE",
    "Outline",
    "OutlineError",
    "read_keypoints",
    "read_outline",
    "write_outline_dxf",
]

_DXF_INSUNITS = {1: "in", 2: "ft", 4: "mm", 5: "cm", 6: "m"}
_DXF_CLOSED_TYPES = ("LWPOLYLINE", "POLYLINE", "SPLINE", "CIRCLE", "ELLIPSE")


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
    piece: str | None = None,
    size: str | None = None,
    unfold: bool = True,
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
        piece: AAMA / ASTM files: the piece's name (needed where the file holds several).
        size: AAMA / ASTM files: the piece's size (needed where it comes in several).
        unfold: AAMA / ASTM files: mirror a piece cut on the fold into the whole panel.

    Returns:
        The outline in metres (for a pattern piece: grain along +y, notches as keypoints).

    Raises:
        FileNotFoundError: the file does not exist.
        OutlineError: the file cannot be parsed, declares unknown units, has no closed outline,
            or its outline is self-intersecting; a piece or size that the file does not hold, or
            one given for a file without pattern pieces.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: outline file not found")
    suffix = path.suffix.lower()
    sidecar = Path(keypoints_path) if keypoints_path else path.with_suffix(".keypoints.json")
    if keypoints_path and not sidecar.is_file():
        raise FileNotFoundError(f"{sidecar}: keypoints file not found")
    keypoints = read_keypoints(sidecar, units) if sidecar.is_file() else None
    if suffix == ".dxf":
        document = _open_dxf(path)
        if has_pieces(document):
            pieces = pieces_of(document, path, units, flatten_tolerance_m=flatten_tolerance_m)
            chosen = select_piece(pieces, piece, size)
            return chosen.outline(unfold, keypoints)
        outline = _read_dxf(document, path, units, layer, flatten_tolerance_m)
    elif suffix == ".json":
        outline = _read_json(path, units)
    else:
        raise OutlineError(path, f"unsupported outline format {suffix!r}; use .dxf or .json")
    if piece is not None or size is not None:
        raise OutlineError(
            path,
            "holds a plain outline, not AAMA / ASTM pattern pieces: a piece or size applies only "
            "to pattern files",
        )
    if keypoints is not None:
        outline = Outline(outline.points, keypoints, outline.source)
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


def _open_dxf(path: Path):
    import ezdxf

    try:
        return ezdxf.readfile(path)
    except (OSError, ezdxf.DXFStructureError) as error:
        raise OutlineError(path, f"not a readable DXF file ({error})") from error


def _read_dxf(
    document, path: Path, units: str | None, layer: str | None, tolerance_m: float
) -> Outline:
    from ezdxf import path as dxf_path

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
