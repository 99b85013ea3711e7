"""Write a :class:`~perception.template.TemplateMesh` to a mesh file, and read it back exactly.

A template is written as two files side by side:

* the mesh, for MeshLab or Blender, written by ``trimesh`` in the format its suffix names:
  ``.ply`` (binary), ``.obj`` (text) or ``.stl`` (binary). Vertices are in metres on z = 0.
* a JSON sidecar ``<stem>.template.json`` (``panel.ply`` -> ``panel.template.json``) with what a
  mesh file cannot hold::

      {"format": "rtff-template-mesh", "version": 1, "name": "...", "units": "m",
       "mesh": "panel.ply", "vertex_count": N, "face_count": F,
       "keypoints": {"neckline": 0, ...}, "boundary": [i, ...], "outline": [[x, y], ...],
       "vertices": [[x, y, z], ...]}

The sidecar's ``vertices`` are the exact float64 positions, in template order, and reading takes
the positions from there. A mesh file alone cannot give them back bit for bit: trimesh writes PLY
and STL coordinates as float32 (STL's only kind; trimesh's PLY writer has no float64 option), and
OBJ as fixed-point decimals (written here with 17 decimals, still a few 1e-18 m off for some
coordinates). Bit-exact positions matter: a dataset manifest identifies its template by a hash of
the vertices (:func:`perception.datasets.template_header`). The mesh file's own vertices must agree
with the sidecar's, rounded to the file's precision, to within 1e-9 m.

Faces come from the mesh file. PLY and OBJ keep shared vertices, and trimesh loads them with
``process=False`` in the order written, so their faces are already in template indices. STL stores
a triangle soup (three corners per face, no shared vertices, no vertex order), so each corner is
matched to the nearest sidecar vertex to rebuild the faces in template indices. ``edges`` and
``rest_lengths`` are rebuilt from the faces as :meth:`TemplateMesh.from_outline` builds them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from perception.template import TemplateMesh

MESH_SUFFIXES = (".ply", ".obj", ".stl")
FORMAT = "rtff-template-mesh"
VERSION = 1
TOLERANCE_M = 1e-9
"""How far a mesh file's vertex may be from the sidecar's (rounded to the file's precision)."""

_OBJ_DIGITS = 17  # decimals per OBJ coordinate: below 1e-17 m absolute error
_FILE_DTYPE = {".ply": np.float32, ".obj": np.float64, ".stl": np.float32}


def sidecar_path(path: str | Path) -> Path:
    """The sidecar of a mesh file: ``<stem>.template.json`` in the same directory."""
    path = Path(path)
    return path.with_name(f"{path.stem}.template.json")


def write_template_mesh(template: TemplateMesh, path: str | Path) -> tuple[Path, Path]:
    """Write a template as a mesh file for MeshLab or Blender plus its JSON sidecar.

    Args:
        template: the template to write.
        path: the mesh file; its suffix (``.ply``, ``.obj`` or ``.stl``) chooses the format. An
            existing file and sidecar are overwritten.

    Returns:
        The paths of the mesh file and of the sidecar.

    Raises:
        ValueError: the suffix is not one of :data:`MESH_SUFFIXES`.
        FileNotFoundError: the parent directory does not exist.
    """
    path = Path(path)
    suffix = _suffix(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: directory {path.parent} does not exist")
    mesh = trimesh.Trimesh(template.vertices, template.faces, process=False)
    options = {"digits": _OBJ_DIGITS} if suffix == ".obj" else {}
    mesh.export(path, file_type=suffix[1:], **options)
    sidecar = {
        "format": FORMAT,
        "version": VERSION,
        "name": template.name,
        "units": "m",
        "mesh": path.name,
        "vertex_count": int(template.n_vertices),
        "face_count": int(len(template.faces)),
        "keypoints": {name: int(i) for name, i in template.keypoints.items()},
        "boundary": np.asarray(template.boundary).tolist(),
        "outline": np.asarray(template.outline, dtype=float).tolist(),
        "vertices": np.asarray(template.vertices, dtype=float).tolist(),
    }
    side = sidecar_path(path)
    side.write_text(json.dumps(sidecar) + "\n")
    return path, side


def read_template_mesh(path: str | Path) -> TemplateMesh:
    """Read a template written by :func:`write_template_mesh`.

    Args:
        path: the mesh file; its sidecar ``<stem>.template.json`` must lie beside it.

    Returns:
        The template, with the written vertices (bit for bit), faces, boundary, keypoints, outline
        and name; edges and rest lengths rebuilt from them.

    Raises:
        FileNotFoundError: the mesh file or its sidecar is missing.
        ValueError: an unsupported suffix, or a file that does not describe a valid template (of
            another format or version, counts that disagree, indices out of range, vertices off
            z = 0 or away from the sidecar's); the message names the file and the problem.
    """
    path = Path(path)
    suffix = _suffix(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such mesh file")
    side = sidecar_path(path)
    meta = _read_sidecar(side)
    vertices = np.asarray(meta["vertices"], dtype=float)
    n_vertices, n_faces = meta["vertex_count"], meta["face_count"]
    if vertices.shape != (n_vertices, 3):
        raise ValueError(
            f"{side}: has {vertices.shape[0]} vertices, but vertex_count is {n_vertices}"
        )
    _check_flat(side, vertices)

    mesh = trimesh.load(path, process=False, force="mesh")
    stored, faces = np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) != n_faces:
        raise ValueError(f"{path}: has {len(faces)} faces, but its sidecar says {n_faces}")
    _check_flat(path, stored)
    expected = vertices.astype(_FILE_DTYPE[suffix]).astype(float)
    if suffix == ".stl":
        faces = _soup_faces(path, stored[faces].reshape(-1, 3), expected).reshape(-1, 3)
    elif len(stored) != n_vertices:
        raise ValueError(f"{path}: has {len(stored)} vertices, but its sidecar says {n_vertices}")
    else:
        off = np.linalg.norm(stored - expected, axis=1)
        if off.max(initial=0.0) > TOLERANCE_M:
            raise ValueError(
                f"{path}: vertex {int(off.argmax())} is {off.max():.3g} m from the sidecar's"
            )
    for name, index in meta["keypoints"].items():
        _check_index(side, f"keypoint {name!r}", index, n_vertices)
    for index in meta["boundary"]:
        _check_index(side, "boundary vertex", index, n_vertices)

    edges = np.unique(
        np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1),
        axis=0,
    )
    return TemplateMesh(
        vertices=vertices,
        faces=faces,
        edges=edges,
        rest_lengths=np.linalg.norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], axis=1),
        boundary=np.asarray(meta["boundary"], dtype=np.int64),
        keypoints={name: int(i) for name, i in meta["keypoints"].items()},
        outline=np.asarray(meta["outline"], dtype=float).reshape(-1, 2),
        name=str(meta["name"]),
    )


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        choices = ", ".join(MESH_SUFFIXES)
        raise ValueError(f"{path}: unsupported mesh suffix {path.suffix!r}; use one of {choices}")
    return suffix


def _read_sidecar(side: Path) -> dict:
    if not side.is_file():
        raise FileNotFoundError(f"{side}: missing template sidecar")
    try:
        meta = json.loads(side.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{side}: not JSON ({error})") from error
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ValueError(f"{side}: format is {found!r}, expected {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise ValueError(f"{side}: version {meta.get('version')!r} is not supported ({VERSION})")
    keys = ("name", "vertex_count", "face_count", "keypoints", "boundary", "outline", "vertices")
    missing = [key for key in keys if key not in meta]
    if missing:
        raise ValueError(f"{side}: missing {', '.join(missing)}")
    return meta


def _check_flat(source: Path, vertices: np.ndarray) -> None:
    z = np.abs(vertices[:, 2])
    if z.max(initial=0.0) > TOLERANCE_M:
        raise ValueError(f"{source}: vertex {int(z.argmax())} is off z = 0 (z = {z.max():.3g} m)")


def _check_index(side: Path, what: str, index: object, n_vertices: int) -> None:
    if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < n_vertices:
        raise ValueError(f"{side}: {what} index {index!r} is out of range 0..{n_vertices - 1}")


def _soup_faces(path: Path, corners: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """(3F,) template index of each STL corner: the nearest (float32-rounded) sidecar vertex."""
    if len(np.unique(expected, axis=0)) < len(expected):
        raise ValueError(f"{path}: two sidecar vertices coincide at float32 precision")
    distance, index = cKDTree(expected).query(corners)
    if len(corners) and distance.max() > TOLERANCE_M:
        corner = int(distance.argmax())
        raise ValueError(
            f"{path}: corner {corner % 3} of face {corner // 3} is {distance.max():.3g} m from "
            "every sidecar vertex"
        )
    return index.astype(np.int64)
