import json

import numpy as np
import pytest

from perception.meshing import doubled_signed_areas
from perception.outline import Outline, OutlineError, read_outline, write_outline_dxf
from perception.template import (
    TemplateMesh,
    clear_mesh_cache,
    default_panel_path,
    default_template,
)

CAD_KEYPOINTS_MM = {
    "neckline": (0.0, 470.0),
    "left_shoulder": (-150.0, 500.0),
    "right_shoulder": (150.0, 500.0),
    "left_armhole": (-200.0, 340.0),
    "right_armhole": (200.0, 340.0),
    "left_hem_corner": (-200.0, 0.0),
    "right_hem_corner": (200.0, 0.0),
    "hem_center": (0.0, 0.0),
}


def test_default_template_meets_the_quality_bar(template):
    assert abs(template.n_vertices - 562) <= 5
    assert template.min_angle_deg >= 20.0
    assert abs(template.area / template.outline_area - 1.0) <= 0.005
    assert np.all(template.vertices[:, 2] == 0.0)


def test_default_template_is_the_400_by_550_mm_panel_centred_on_its_centroid(template):
    width, height = np.ptp(template.vertices[:, :2], axis=0)
    assert width == pytest.approx(0.400, abs=1e-9)
    assert height == pytest.approx(0.550, abs=1e-9)
    areas = doubled_signed_areas(template.vertices, template.faces)
    centroid = np.average(
        template.vertices[template.faces].mean(axis=1)[:, :2], axis=0, weights=areas
    )
    assert np.linalg.norm(centroid) < 1e-3


def test_default_keypoints_sit_where_the_cad_drawing_puts_them(template):
    outline = read_outline(default_panel_path())
    offset = outline.centroid
    for name, (x_mm, y_mm) in CAD_KEYPOINTS_MM.items():
        expected = np.array([x_mm, y_mm]) / 1000.0 - offset
        actual = template.vertices[template.keypoints[name], :2]
        np.testing.assert_allclose(actual, expected, atol=1e-9, err_msg=name)
    assert set(template.keypoints.values()) <= set(template.boundary.tolist())


def test_keypoint_sides_follow_the_drawing(template):
    xy = template.vertices[:, :2]
    assert (
        xy[template.keypoints["left_shoulder"], 0] < 0 < xy[template.keypoints["right_shoulder"], 0]
    )
    assert xy[template.keypoints["neckline"], 1] > 0 > xy[template.keypoints["hem_center"], 1]


def test_mesh_is_deterministic():
    clear_mesh_cache()
    a = default_template()
    clear_mesh_cache()
    b = default_template()
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)


def test_a_remembered_mesh_is_a_copy_that_later_loads_do_not_share():
    a = default_template()
    original = a.vertices[0, 0]
    a.vertices[0, 0] += 1.0
    a.faces[0] = 0
    b = default_template()
    assert b.vertices[0, 0] == original and b.faces[0].tolist() != [0, 0, 0]
    assert not np.shares_memory(a.faces, b.faces)


@pytest.mark.parametrize("count", [60, 300, 1000])
def test_requested_vertex_count_is_exact(count):
    mesh = default_template(n_vertices=count)
    assert mesh.n_vertices == count
    assert mesh.min_angle_deg >= 20.0


def test_edges_and_rest_lengths_are_consistent(template):
    assert np.all(template.edges[:, 0] < template.edges[:, 1])
    assert len(np.unique(template.edges, axis=0)) == len(template.edges)
    lengths = np.linalg.norm(
        template.vertices[template.edges[:, 1]] - template.vertices[template.edges[:, 0]], axis=1
    )
    np.testing.assert_allclose(template.rest_lengths, lengths)
    # Euler characteristic of a disk: V - E + F = 1
    assert template.n_vertices - len(template.edges) + len(template.faces) == 1


def test_faces_are_counter_clockwise_and_boundary_is_one_ordered_loop(template):
    assert np.all(doubled_signed_areas(template.vertices, template.faces) > 0)
    loop = template.vertices[template.boundary, :2]
    steps = np.linalg.norm(np.roll(loop, -1, axis=0) - loop, axis=1)
    assert steps.max() < 3 * template.mean_edge_length
    shoelace = 0.5 * np.sum(
        loop[:, 0] * np.roll(loop[:, 1], -1) - loop[:, 1] * np.roll(loop[:, 0], -1)
    )
    assert shoelace == pytest.approx(template.area, rel=1e-9)


def test_vertex_areas_sum_to_the_mesh_area(template):
    assert template.vertex_areas.sum() == pytest.approx(template.area)


def test_scale_shrinks_lengths_and_keeps_vertex_order(template):
    small = default_template(scale=0.8)
    assert small.n_vertices == template.n_vertices
    assert small.area == pytest.approx(0.64 * template.area, rel=0.01)
    rescaled = template.scaled(0.8)
    np.testing.assert_allclose(rescaled.vertices, 0.8 * template.vertices)
    np.testing.assert_allclose(rescaled.rest_lengths, 0.8 * template.rest_lengths)


def test_concave_outline_without_keypoints_gets_its_corners_as_keypoints():
    l_shape = np.array([[0, 0], [0.4, 0], [0.4, 0.15], [0.15, 0.15], [0.15, 0.4], [0, 0.4]])
    mesh = TemplateMesh.from_outline(Outline(l_shape, source="L"), n_vertices=250)
    assert mesh.n_vertices == 250
    assert sorted(mesh.keypoints) == [f"corner_{k}" for k in range(6)]
    centred = l_shape - Outline(l_shape).centroid
    corner_xy = mesh.vertices[mesh.keypoint_indices, :2]
    assert np.max(np.min(np.linalg.norm(corner_xy[:, None] - centred[None], axis=2), axis=0)) < 1e-9
    assert mesh.min_angle_deg >= 20.0
    assert abs(mesh.area / mesh.outline_area - 1.0) <= 0.005


def test_circle_from_dxf(tmp_path):
    import ezdxf

    document = ezdxf.new()
    document.header["$INSUNITS"] = 5  # cm
    document.modelspace().add_circle((3.0, 4.0), radius=15.0)
    path = tmp_path / "disc.dxf"
    document.saveas(path)
    mesh = TemplateMesh.load(path, n_vertices=200)
    assert mesh.area == pytest.approx(np.pi * 0.15**2, rel=0.005)
    assert mesh.min_angle_deg >= 20.0
    assert mesh.name == "disc"


def test_spline_outline_from_dxf(tmp_path):
    import ezdxf

    document = ezdxf.new()
    document.header["$INSUNITS"] = 4
    control = [(0, 0), (300, -50), (400, 200), (200, 350), (-50, 200), (0, 0)]
    document.modelspace().add_spline(control).closed = True
    path = tmp_path / "spline.dxf"
    document.saveas(path)
    outline = read_outline(path)
    mesh = TemplateMesh.from_outline(outline, n_vertices=150)
    assert mesh.n_vertices == 150
    assert abs(mesh.area / outline.area - 1.0) <= 0.005


@pytest.mark.parametrize("units,scale", [("mm", 1e-3), ("cm", 1e-2), ("in", 0.0254), ("m", 1.0)])
def test_dxf_round_trip_honours_units(tmp_path, units, scale):
    points = np.array([[0.0, 0.0], [0.25, 0.0], [0.3, 0.2], [0.05, 0.25]])
    path = tmp_path / f"quad_{units}.dxf"
    write_outline_dxf(path, points, units=units)
    read_back = read_outline(path)
    np.testing.assert_allclose(read_back.points, points, atol=1e-12)
    assert read_outline(path, units="m").points.max() == pytest.approx(0.3 / scale)


def test_dxf_bulges_become_arcs(tmp_path):
    # a 0.2 m square whose top edge is a half circle bulging outwards (bulge 1 = 180 degrees)
    points = np.array([[0.0, 0.0], [0.2, 0.0], [0.2, 0.2], [0.0, 0.2]])
    path = tmp_path / "arch.dxf"
    write_outline_dxf(path, points, bulges=np.array([0.0, 0.0, 1.0, 0.0]))
    outline = read_outline(path)
    assert outline.area == pytest.approx(0.04 + 0.5 * np.pi * 0.1**2, rel=1e-3)


def test_json_outline_with_sidecar_keypoints(tmp_path):
    path = tmp_path / "panel.json"
    path.write_text(
        json.dumps({"units": "mm", "outline": [[0, 0], [300, 0], [300, 200], [0, 200]]})
    )
    (tmp_path / "panel.keypoints.json").write_text(
        json.dumps({"units": "mm", "keypoints": {"bottom_middle": [150, 0], "middle": [150, 100]}})
    )
    mesh = TemplateMesh.load(path, n_vertices=120)
    assert sorted(mesh.keypoints) == ["bottom_middle", "middle"]
    np.testing.assert_allclose(mesh.vertices[mesh.keypoints["middle"], :2], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        mesh.vertices[mesh.keypoints["bottom_middle"], :2], [0.0, -0.1], atol=1e-12
    )


def test_bare_json_point_list_needs_units(tmp_path):
    path = tmp_path / "bare.json"
    path.write_text(json.dumps([[0, 0], [1, 0], [1, 1], [0, 1]]))
    with pytest.raises(OutlineError, match="bare.json: no units"):
        read_outline(path)
    assert read_outline(path, units="m").area == pytest.approx(1.0)


def _write_lwpolyline(path, points, closed=True, insunits=4):
    import ezdxf

    document = ezdxf.new()
    document.header["$INSUNITS"] = insunits
    document.modelspace().add_lwpolyline(points, close=closed)
    document.saveas(path)
    return path


def test_open_outline_is_rejected(tmp_path):
    path = _write_lwpolyline(
        tmp_path / "open.dxf", [(0, 0), (100, 0), (100, 100), (0, 100)], closed=False
    )
    with pytest.raises(OutlineError, match=r"open\.dxf: outline is open"):
        read_outline(path)


def test_self_intersecting_outline_is_rejected(tmp_path):
    path = _write_lwpolyline(tmp_path / "bowtie.dxf", [(0, 0), (100, 100), (100, 0), (0, 100)])
    with pytest.raises(OutlineError, match=r"bowtie\.dxf: outline is self-intersecting"):
        read_outline(path)


def test_unknown_units_are_rejected(tmp_path):
    path = _write_lwpolyline(tmp_path / "unitless.dxf", [(0, 0), (100, 0), (100, 100)], insunits=0)
    with pytest.raises(OutlineError, match=r"unitless\.dxf: unknown units \(\$INSUNITS=0\)"):
        read_outline(path)
    assert read_outline(path, units="mm").area == pytest.approx(0.005)
    with pytest.raises(OutlineError, match="unknown units 'furlong'"):
        read_outline(path, units="furlong")


def test_too_few_vertices_are_rejected():
    with pytest.raises(OutlineError, match=r"tshirt_front_panel\.dxf: 10 vertices requested"):
        default_template(n_vertices=10)


def test_missing_file_is_reported_by_name(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nowhere\.dxf: outline file not found"):
        TemplateMesh.load(tmp_path / "nowhere.dxf")


def test_unsupported_format_and_garbage_files_are_rejected(tmp_path):
    (tmp_path / "panel.svg").write_text("<svg/>")
    with pytest.raises(OutlineError, match="unsupported outline format '.svg'"):
        read_outline(tmp_path / "panel.svg")
    (tmp_path / "broken.dxf").write_text("this is not a dxf")
    with pytest.raises(OutlineError, match=r"broken\.dxf: not a readable DXF"):
        read_outline(tmp_path / "broken.dxf")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(OutlineError, match=r"broken\.json: invalid JSON"):
        read_outline(tmp_path / "broken.json")


def test_keypoint_outside_the_panel_is_rejected():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    outline = Outline(square, {"far": np.array([3.0, 3.0])}, source="square.json")
    with pytest.raises(OutlineError, match="square.json: keypoint 'far'.*outside the outline"):
        TemplateMesh.from_outline(outline, n_vertices=50)


def test_bad_scale_is_rejected():
    with pytest.raises(OutlineError, match="scale must be a positive number"):
        default_template(scale=0.0)


def test_closed_polyline_entity_is_read(tmp_path):
    import ezdxf

    document = ezdxf.new()
    document.header["$INSUNITS"] = 6  # metres
    document.modelspace().add_polyline2d([(0, 0), (0.3, 0), (0.3, 0.2), (0, 0.2)], close=True)
    document.modelspace().add_lwpolyline([(5, 5), (6, 5)])  # an open construction line is ignored
    path = tmp_path / "poly.dxf"
    document.saveas(path)
    assert read_outline(path).area == pytest.approx(0.06)


def test_layer_selects_the_outline(tmp_path):
    import ezdxf

    document = ezdxf.new()
    document.header["$INSUNITS"] = 6
    space = document.modelspace()
    space.add_lwpolyline([(0, 0), (1, 0), (1, 1), (0, 1)], close=True, dxfattribs={"layer": "CUT"})
    space.add_lwpolyline([(0, 0), (0.5, 0), (0.5, 0.5)], close=True, dxfattribs={"layer": "SEAM"})
    path = tmp_path / "layers.dxf"
    document.saveas(path)
    assert read_outline(path).area == pytest.approx(1.0)
    assert read_outline(path, layer="SEAM").area == pytest.approx(0.125)
    with pytest.raises(OutlineError, match="no closed outline on layer 'NONE'"):
        read_outline(path, layer="NONE")
