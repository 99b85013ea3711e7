import shutil

import pytest
from tree_harness import TreeHarness

from app import view_tree
from behaviors.config import TreeConfig


def test_draws_ascii_and_dot_and_says_why_images_are_missing(tmp_path, monkeypatch):
    monkeypatch.setattr(view_tree.shutil, "which", lambda program: None)
    drawing = view_tree.draw_tree(tmp_path)
    assert set(drawing.files) == {"txt", "dot"}
    assert "graphviz" in drawing.missing.lower()
    dot = drawing.files["dot"].read_text()
    for name in ("Safety", "ServoPhase", "GraspForHandoff", "RunCoarsePolicy", "SendArmCommand"):
        assert name in dot and name in drawing.ascii
    assert drawing.files["txt"].read_text().strip() == drawing.ascii.strip()


def test_the_without_vs_variant_draws_without_servo(tmp_path, monkeypatch):
    monkeypatch.setattr(view_tree.shutil, "which", lambda program: None)
    drawing = view_tree.draw_tree(tmp_path, TreeConfig(visual_servo=False), blackboard=True)
    assert "ServoPhase" not in drawing.ascii and "HasTimeElapsed" in drawing.ascii
    assert "/fabric/estimate" in drawing.files["dot"].read_text()


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz 'dot' is not installed")
def test_renders_svg_and_png_with_graphviz(tmp_path):
    drawing = view_tree.draw_tree(tmp_path)
    assert drawing.missing == ""
    assert drawing.files["svg"].read_text().lstrip().startswith("<?xml")
    assert drawing.files["png"].read_bytes()[:4] == b"\x89PNG"


def test_live_snapshot_marks_the_status_of_the_ticked_nodes(template):
    h = TreeHarness(template)
    h.fabric(0.5, 0.2)
    h.tick()
    snapshot = view_tree.live_snapshot(h.root)
    line = next(line for line in snapshot.splitlines() if "RunCoarsePolicy" in line)
    assert "[*]" in line and "‖ē‖=0.200 m" in line  # RUNNING, with its feedback message
    assert "Φ=0.5 >= 0.95: fails" in snapshot
