import json

import numpy as np
import pytest
import trimesh

from perception.datasets import template_header
from perception.mesh_io import MESH_SUFFIXES, read_template_mesh, write_template_mesh


def _rewrite_sidecar(sidecar, **changes):
    meta = json.loads(sidecar.read_text())
    meta.update(changes)
    sidecar.write_text(json.dumps(meta))


def _export(path, vertices, faces):
    trimesh.Trimesh(vertices, faces, process=False).export(path)


def _fails(error, path, problem, call, *args):
    with pytest.raises(error) as caught:
        call(*args)
    message = str(caught.value)
    assert str(path) in message and problem in message and "\n" not in message


@pytest.mark.parametrize("shape", ["template", "rectangle"])
@pytest.mark.parametrize("suffix", MESH_SUFFIXES)
def test_round_trip_is_exact(tmp_path, request, shape, suffix):
    original = request.getfixturevalue(shape)
    mesh_path, sidecar = write_template_mesh(original, tmp_path / f"panel{suffix}")
    assert (mesh_path, sidecar) == (tmp_path / f"panel{suffix}", tmp_path / "panel.template.json")

    back = read_template_mesh(mesh_path)

    # Bit for bit, whatever the file's precision: the sidecar holds the float64 positions.
    assert np.array_equal(back.vertices, original.vertices)
    assert template_header(back) == template_header(original)
    for field in ("faces", "edges", "rest_lengths", "boundary", "outline"):
        assert np.array_equal(getattr(back, field), getattr(original, field)), field
    assert back.keypoints == original.keypoints
    assert list(back.keypoints) == list(original.keypoints)
    assert back.name == original.name


@pytest.mark.parametrize("suffix", MESH_SUFFIXES)
def test_written_file_is_a_mesh_that_trimesh_opens(tmp_path, template, suffix):
    mesh_path, sidecar = write_template_mesh(template, tmp_path / f"panel{suffix}")
    mesh = trimesh.load(mesh_path, process=False, force="mesh")

    assert isinstance(mesh, trimesh.Trimesh)
    assert len(mesh.faces) == len(template.faces)
    corners = mesh.vertices[mesh.faces]
    if suffix == ".stl":  # a soup of float32 corners, face by face in template order
        assert len(mesh.vertices) == 3 * len(template.faces)
        expected = template.vertices.astype(np.float32)[template.faces]
        assert np.array_equal(corners, expected)
    else:  # shared vertices, loaded in the order written
        assert len(mesh.vertices) == template.n_vertices
        assert np.array_equal(mesh.faces, template.faces)
    if suffix == ".ply":  # trimesh's PLY writer stores float32
        assert np.array_equal(mesh.vertices, template.vertices.astype(np.float32))
    if suffix == ".obj":  # 17 fixed decimals: within 1e-17 m, though not always bit for bit
        np.testing.assert_allclose(mesh.vertices, template.vertices, rtol=0, atol=1e-17)

    meta = json.loads(sidecar.read_text())
    assert meta["format"] == "rtff-template-mesh" and meta["version"] == 1
    assert meta["units"] == "m" and meta["mesh"] == mesh_path.name
    assert meta["vertex_count"] == template.n_vertices
    assert meta["face_count"] == len(template.faces)


@pytest.mark.parametrize("suffix", MESH_SUFFIXES)
def test_missing_sidecar(tmp_path, rectangle, suffix):
    mesh_path, sidecar = write_template_mesh(rectangle, tmp_path / f"panel{suffix}")
    sidecar.unlink()
    _fails(FileNotFoundError, sidecar, "missing template sidecar", read_template_mesh, mesh_path)


def test_missing_mesh_file(tmp_path):
    path = tmp_path / "absent.ply"
    _fails(FileNotFoundError, path, "no such mesh file", read_template_mesh, path)


@pytest.mark.parametrize(
    ("changes", "problem"),
    [
        ({"format": "something-else"}, "format is 'something-else'"),
        ({"version": 2}, "version 2 is not supported"),
        ({"vertex_count": 149}, "but vertex_count is 149"),
        ({"face_count": 7}, "but its sidecar says 7"),
        ({"keypoints": {"corner_0": 150}}, "keypoint 'corner_0' index 150 is out of range"),
        ({"keypoints": {"corner_0": -1}}, "keypoint 'corner_0' index -1 is out of range"),
        ({"boundary": [0, 1, 150]}, "boundary vertex index 150 is out of range"),
    ],
)
def test_bad_sidecar(tmp_path, rectangle, changes, problem):
    mesh_path, sidecar = write_template_mesh(rectangle, tmp_path / "panel.ply")
    _rewrite_sidecar(sidecar, **changes)
    failing = mesh_path if "face_count" in changes else sidecar
    _fails(ValueError, failing, problem, read_template_mesh, mesh_path)


def test_sidecar_that_is_not_json(tmp_path, rectangle):
    mesh_path, sidecar = write_template_mesh(rectangle, tmp_path / "panel.obj")
    sidecar.write_text("{not json")
    _fails(ValueError, sidecar, "not JSON", read_template_mesh, mesh_path)


@pytest.mark.parametrize("suffix", [".ply", ".obj"])
def test_mesh_file_with_other_vertex_count(tmp_path, rectangle, suffix):
    mesh_path, _ = write_template_mesh(rectangle, tmp_path / f"panel{suffix}")
    extra = np.vstack([rectangle.vertices, [[1.0, 1.0, 0.0]]])
    faces = rectangle.faces.copy()
    faces[-1] = [0, 1, len(extra) - 1]  # same face count; the extra vertex is referenced
    _export(mesh_path, extra, faces)
    problem = f"has {len(extra)} vertices, but its sidecar says {rectangle.n_vertices}"
    _fails(ValueError, mesh_path, problem, read_template_mesh, mesh_path)


@pytest.mark.parametrize("suffix", MESH_SUFFIXES)
def test_mesh_file_with_other_face_count(tmp_path, rectangle, suffix):
    mesh_path, _ = write_template_mesh(rectangle, tmp_path / f"panel{suffix}")
    _export(mesh_path, rectangle.vertices, rectangle.faces[:-1])
    problem = f"has {len(rectangle.faces) - 1} faces, but its sidecar says {len(rectangle.faces)}"
    _fails(ValueError, mesh_path, problem, read_template_mesh, mesh_path)


@pytest.mark.parametrize("suffix", MESH_SUFFIXES)
def test_mesh_file_off_the_plane(tmp_path, rectangle, suffix):
    mesh_path, _ = write_template_mesh(rectangle, tmp_path / f"panel{suffix}")
    lifted = rectangle.vertices.copy()
    lifted[5, 2] = 1e-3
    _export(mesh_path, lifted, rectangle.faces)
    _fails(ValueError, mesh_path, "vertex ", read_template_mesh, mesh_path)
    _fails(ValueError, mesh_path, "is off z = 0", read_template_mesh, mesh_path)


def test_sidecar_off_the_plane(tmp_path, rectangle):
    mesh_path, sidecar = write_template_mesh(rectangle, tmp_path / "panel.stl")
    lifted = rectangle.vertices.copy()
    lifted[5, 2] = 1e-3
    _rewrite_sidecar(sidecar, vertices=lifted.tolist())
    _fails(ValueError, sidecar, "vertex 5 is off z = 0", read_template_mesh, mesh_path)


@pytest.mark.parametrize("suffix", [".ply", ".obj"])
def test_mesh_file_vertex_moved_away_from_the_sidecar(tmp_path, rectangle, suffix):
    mesh_path, _ = write_template_mesh(rectangle, tmp_path / f"panel{suffix}")
    moved = rectangle.vertices.copy()
    moved[7, 0] += 1e-6
    _export(mesh_path, moved, rectangle.faces)
    _fails(ValueError, mesh_path, "vertex 7 is ", read_template_mesh, mesh_path)


def test_stl_corner_far_from_every_sidecar_vertex(tmp_path, rectangle):
    mesh_path, _ = write_template_mesh(rectangle, tmp_path / "panel.stl")
    moved = rectangle.vertices.copy()
    moved[rectangle.faces[0, 1], 1] += 1e-6  # its first corner in the soup: face 0, corner 1
    _export(mesh_path, moved, rectangle.faces)
    problem = "corner 1 of face 0 is 1e-06 m from every sidecar vertex"
    _fails(ValueError, mesh_path, problem, read_template_mesh, mesh_path)


@pytest.mark.parametrize("name", ["panel.off", "panel", "panel.json"])
def test_unsupported_suffix(tmp_path, rectangle, name):
    path = tmp_path / name
    _fails(ValueError, path, "unsupported mesh suffix", write_template_mesh, rectangle, path)
    _fails(ValueError, path, "unsupported mesh suffix", read_template_mesh, path)
    assert not path.exists()


def test_missing_parent_directory(tmp_path, rectangle):
    path = tmp_path / "absent" / "panel.ply"
    _fails(FileNotFoundError, path, "does not exist", write_template_mesh, rectangle, path)
    assert not path.parent.exists()
