"""AAMA / ASTM D6673 pattern files: pieces in blocks, split cut lines, folds, grain, notches."""

import ezdxf
import numpy as np
import pytest
import shapely
from pattern_files import (
    FRONT_FOLD,
    Piece,
    front_half,
    sleeve,
    tee_pattern,
    write_pattern,
)

from perception.outline import OutlineError, read_outline, write_outline_dxf
from perception.pattern_pieces import describe, read_pattern, select_piece
from perception.template import TemplateMesh

INCH = 0.0254


def _front(path, **piece):
    defaults = dict(mirror=FRONT_FOLD, grain=np.array([[4.0, 4.0], [4.0, 14.0]]))
    return write_pattern(path, [Piece("FRONT", front_half(), **{**defaults, **piece})])


def test_a_graded_file_lists_every_piece_in_every_size(tmp_path):
    pieces = read_pattern(tee_pattern(tmp_path / "tee.dxf"))
    assert [(p.name, p.size) for p in pieces] == [
        (name, size) for size in ("S", "M", "L") for name in ("FRONT", "SLEEVE")
    ]
    assert describe(pieces) == "FRONT (S, M, L), SLEEVE (S, M, L)"


def test_the_chosen_piece_has_its_closed_boundary_in_metres(tmp_path):
    pieces = read_pattern(tee_pattern(tmp_path / "tee.dxf"))
    front = select_piece(pieces, "front", "m")  # names and sizes match regardless of case
    assert (front.name, front.size) == ("FRONT", "M")
    expected = shapely.Polygon((front_half() + [30.0, 0.0]) * INCH)  # inserted at x = 30 in
    assert front.area == pytest.approx(expected.area, rel=1e-9)
    assert shapely.Polygon(front.boundary).symmetric_difference(expected).area < 1e-9
    assert front.gap_m == pytest.approx(0.0, abs=1e-12)  # its four polylines meet exactly
    assert len(front.drill_holes) == 1


def test_inserts_place_pieces_with_their_translation_and_rotation(tmp_path):
    pieces = read_pattern(tee_pattern(tmp_path / "tee.dxf"))
    sleeve_l = select_piece(pieces, "SLEEVE", "L")
    block = shapely.Polygon(sleeve() * 1.06 * INCH)
    placed = shapely.affinity.translate(
        shapely.affinity.rotate(block, 30.0, origin=(0, 0)), 60.0 * INCH, 40.0 * INCH
    )
    assert shapely.Polygon(sleeve_l.boundary).symmetric_difference(placed).area < 1e-9


def test_unfolding_mirrors_the_half_into_a_panel_of_twice_its_area(tmp_path):
    front = select_piece(read_pattern(tee_pattern(tmp_path / "tee.dxf")), "FRONT", "M")
    whole = front.unfolded()
    assert whole.area == pytest.approx(2.0 * front.area, rel=1e-9)
    assert whole.mirror is None
    mirrored = whole.boundary * [-1.0, 1.0] + [60.0 * INCH, 0.0]  # about the fold, x = 30 in
    assert (
        shapely.Polygon(mirrored).symmetric_difference(shapely.Polygon(whole.boundary)).area < 1e-9
    )
    # three notches on the half, none on the fold: six on the panel
    assert len(front.notches) == 3 and len(whole.notches) == 6


def test_a_mirror_line_a_hair_off_the_boundary_still_unfolds_and_one_across_it_does_not(tmp_path):
    (piece,) = read_pattern(_front(tmp_path / "hair.dxf", mirror=FRONT_FOLD + [1e-5, 0.0]))
    assert piece.unfolded().area == pytest.approx(2.0 * piece.area, rel=1e-5)
    (piece,) = read_pattern(_front(tmp_path / "across.dxf", mirror=FRONT_FOLD + [4.0, 0.0]))
    with pytest.raises(OutlineError, match="mirror line does not run along its boundary"):
        piece.unfolded()


def test_the_grain_line_points_the_panel_up(tmp_path):
    pieces = read_pattern(tee_pattern(tmp_path / "tee.dxf"))
    sleeve_m = select_piece(pieces, "SLEEVE", "M")  # drawn turned by 30 degrees
    outline = sleeve_m.outline()
    upright = shapely.Polygon(sleeve() * INCH)
    centred = shapely.affinity.translate(
        shapely.Polygon(outline.points),
        *(-np.asarray(shapely.Polygon(outline.points).centroid.coords[0])),
    )
    reference = shapely.affinity.translate(upright, *(-np.asarray(upright.centroid.coords[0])))
    assert centred.symmetric_difference(reference).area < 1e-9
    # without a grain line the drawing's axes stay
    plain = write_pattern(tmp_path / "plain.dxf", [Piece("SLEEVE", sleeve(), rotation_deg=30.0)])
    (piece,) = read_pattern(plain)
    assert np.allclose(piece.outline().points, piece.boundary)


def test_notches_become_keypoints_on_the_outline_in_order(tmp_path):
    front = select_piece(read_pattern(tee_pattern(tmp_path / "tee.dxf")), "FRONT", "M")
    outline = front.outline()
    names = list(outline.keypoints)
    assert names == [f"notch_{k}" for k in range(6)]
    ring = shapely.Polygon(outline.points).exterior
    positions = [ring.project(shapely.Point(outline.keypoints[n])) for n in names]
    assert positions == sorted(positions)
    assert max(ring.distance(shapely.Point(outline.keypoints[n])) for n in names) < 1e-9
    template = TemplateMesh.from_outline(outline)
    assert all(n in template.keypoints for n in names)
    assert np.all(template.is_boundary[[template.keypoints[n] for n in names]])


def test_a_piece_kept_folded_is_the_half(tmp_path):
    front = select_piece(read_pattern(tee_pattern(tmp_path / "tee.dxf")), "FRONT", "S")
    assert front.outline(unfold=False).area == pytest.approx(front.area, rel=1e-9)


@pytest.mark.parametrize(
    ("units_text", "insunits", "scale", "units"),
    [
        ("ENGLISH", None, 1.0, None),
        ("METRIC", None, 25.4, None),  # METRIC: millimetres
        ("METRIC", 5, 2.54, None),  # METRIC with $INSUNITS = cm
        (None, 4, 25.4, None),  # no text: $INSUNITS decides
        (None, None, 25.4, "mm"),  # nothing stated: the caller says
    ],
)
def test_units_come_from_the_file_text_the_header_or_the_caller(
    tmp_path, units_text, insunits, scale, units
):
    path = write_pattern(
        tmp_path / "units.dxf",
        [Piece("SLEEVE", sleeve() * scale)],
        units_text=units_text,
        insunits=insunits,
    )
    (piece,) = read_pattern(path, units=units)
    assert piece.area == pytest.approx(shapely.Polygon(sleeve() * INCH).area, rel=1e-9)


@pytest.mark.parametrize(("word", "scale"), [("Inches", 1.0), ("MM", 25.4), ("centimetres", 2.54)])
def test_units_written_as_a_unit_name_are_understood(tmp_path, word, scale):
    path = write_pattern(tmp_path / "u.dxf", [Piece("SLEEVE", sleeve() * scale)], units_text=word)
    (piece,) = read_pattern(path)
    assert piece.area == pytest.approx(shapely.Polygon(sleeve() * INCH).area, rel=1e-9)
    unknown = write_pattern(tmp_path / "x.dxf", [Piece("SLEEVE", sleeve())], units_text="CUBITS")
    with pytest.raises(OutlineError, match="unknown units 'CUBITS'"):
        read_pattern(unknown)


def test_names_and_sizes_may_come_from_the_inserts_attributes(tmp_path):
    document = ezdxf.new("R2000")
    block = document.blocks.new("P7")
    block.add_lwpolyline(sleeve().tolist(), close=True, dxfattribs={"layer": "1"})
    block.add_attdef("PIECE_NAME", (0, 0))
    block.add_attdef("SIZE", (0, 1))
    document.modelspace().add_text("Units: ENGLISH")
    insert = document.modelspace().add_blockref("P7", (0.0, 0.0))
    insert.add_auto_attribs({"PIECE_NAME": "CUFF", "SIZE": "XL"})
    document.saveas(tmp_path / "attribs.dxf")
    (piece,) = read_pattern(tmp_path / "attribs.dxf")
    assert (piece.name, piece.size) == ("CUFF", "XL")


def test_a_file_without_units_asks_for_them(tmp_path):
    path = write_pattern(tmp_path / "bare.dxf", [Piece("SLEEVE", sleeve())], units_text=None)
    with pytest.raises(OutlineError, match="no units.*--units"):
        read_pattern(path)


def test_an_r12_file_with_old_polylines_is_read(tmp_path):
    path = write_pattern(tmp_path / "r12.dxf", [Piece("SLEEVE", sleeve())], version="R12")
    (piece,) = read_pattern(path)
    assert piece.area == pytest.approx(shapely.Polygon(sleeve() * INCH).area, rel=1e-9)


def test_an_astm_sew_line_and_cut_lines_drawn_as_lines_are_read(tmp_path):
    path = write_pattern(
        tmp_path / "astm.dxf", [Piece("SLEEVE", sleeve(), as_lines=True)], astm=True
    )
    (piece,) = read_pattern(path)
    assert piece.area == pytest.approx(shapely.Polygon(sleeve() * INCH).area, rel=1e-9)


def test_drill_holes_drawn_as_circles_and_a_round_piece_are_read(tmp_path):
    holes = [(0.0, 5.0), (1.0, 8.0)]
    path = _front(tmp_path / "drills.dxf", drill_holes=holes, drill_as_circles=True)
    (piece,) = read_pattern(path)
    np.testing.assert_allclose(piece.drill_holes, np.asarray(holes) * INCH, atol=1e-9)
    document = ezdxf.new("R2000")
    document.blocks.new("PATCH").add_circle((0.0, 0.0), 2.0, dxfattribs={"layer": "1"})
    document.modelspace().add_text("Units: ENGLISH")
    document.modelspace().add_blockref("PATCH", (5.0, 5.0))
    document.saveas(tmp_path / "patch.dxf")
    (patch,) = read_pattern(tmp_path / "patch.dxf")
    # flattened to 0.2 mm chords: a little under the circle's area
    assert patch.name == "PATCH" and patch.area == pytest.approx(np.pi * (2 * INCH) ** 2, rel=3e-3)


def test_a_small_gap_is_bridged_and_reported(tmp_path):
    (piece,) = read_pattern(_front(tmp_path / "gap.dxf", gap=0.01))  # 0.25 mm
    assert piece.gap_m == pytest.approx(0.01 * INCH, rel=1e-6)


def test_a_gap_beyond_the_tolerance_names_the_piece(tmp_path):
    with pytest.raises(OutlineError, match=r"piece FRONT: its boundary has a gap of 2\.54 mm"):
        read_pattern(_front(tmp_path / "gap.dxf", gap=0.1))
    assert read_pattern(_front(tmp_path / "gap2.dxf", gap=0.1), join_tolerance_m=3e-3)


def test_malformed_pieces_give_one_line_errors(tmp_path):
    no_boundary = write_pattern(tmp_path / "a.dxf", [Piece("YOKE", sleeve(), with_boundary=False)])
    with pytest.raises(OutlineError, match="piece YOKE has no boundary on layer 1"):
        read_pattern(no_boundary)
    twice = write_pattern(
        tmp_path / "b.dxf", [Piece("YOKE", sleeve(), extra_boundary=sleeve() + 0.5)]
    )
    with pytest.raises(OutlineError, match="piece YOKE has 2 separate boundaries"):
        read_pattern(twice)
    ghost = write_pattern(tmp_path / "c.dxf", [Piece("YOKE", sleeve())], missing_block="POCKET")
    with pytest.raises(OutlineError, match="block 'POCKET', which is not defined"):
        read_pattern(ghost)
    for error in (no_boundary, twice, ghost):
        with pytest.raises(OutlineError) as caught:
            read_pattern(error)
        assert "\n" not in str(caught.value)


def test_choosing_a_piece_lists_what_the_file_holds(tmp_path):
    pieces = read_pattern(tee_pattern(tmp_path / "tee.dxf"))
    with pytest.raises(OutlineError, match=r"no piece 'BACK'; .*FRONT \(S, M, L\), SLEEVE"):
        select_piece(pieces, "BACK")
    with pytest.raises(OutlineError, match=r"no size 'XL': FRONT \(S, M, L\)"):
        select_piece(pieces, "FRONT", "XL")
    with pytest.raises(OutlineError, match="choose one with --size"):
        select_piece(pieces, "FRONT")
    with pytest.raises(OutlineError, match="choose one with --piece"):
        select_piece(pieces)
    (single,) = read_pattern(_front(tmp_path / "one.dxf"))
    assert select_piece([single]) is single
    pair = [Piece("SLEEVE", sleeve(), size="M", block="SLV"), Piece("SLEEVE", sleeve(), size="M")]
    pair[1].insert_at = (20.0, 0.0)  # a left and a right sleeve: the first insert
    first, second = read_pattern(write_pattern(tmp_path / "pair.dxf", pair))
    assert select_piece([first, second], "SLEEVE") is first


def test_a_realistic_graded_file_meshes_into_a_good_template(tmp_path):
    path = tee_pattern(tmp_path / "tee.dxf", astm=True)
    template = TemplateMesh.load(path, piece="FRONT", size="M")
    assert abs(template.n_vertices - 562) <= 5
    assert template.min_angle_deg >= 20.0
    assert abs(template.area / template.outline_area - 1.0) <= 0.005
    assert template.name == "tee_FRONT_M"
    width, height = np.ptp(template.outline, axis=0)
    assert width == pytest.approx(16.0 * INCH, rel=1e-6)  # unfolded, grain up
    assert height == pytest.approx(21.0 * INCH, rel=1e-6)


def test_plain_outlines_still_read_and_refuse_a_piece(tmp_path):
    path = tmp_path / "plain.dxf"
    write_outline_dxf(path, front_half() * INCH, units="mm")
    assert read_outline(path).area == pytest.approx(shapely.Polygon(front_half() * INCH).area)
    with pytest.raises(OutlineError, match="not AAMA / ASTM pattern pieces"):
        read_outline(path, piece="FRONT")


def test_the_shipped_example_pattern_holds_two_pieces_in_three_sizes():
    from importlib import resources

    path = resources.files("perception") / "data" / "tshirt_pattern_astm.dxf"
    assert describe(read_pattern(path)) == "FRONT (S, M, L), SLEEVE (S, M, L)"
