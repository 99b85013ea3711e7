import pytest

from app.cli import main
from perception.template import default_panel_path


def test_template_command_reports_and_draws(tmp_path, capsys):
    png = tmp_path / "panel.png"
    assert (
        main(["template", str(default_panel_path()), "--png", str(png), "--vertices", "300"]) == 0
    )
    out = capsys.readouterr().out
    assert "vertices       300" in out
    assert "min angle" in out and "neckline" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_template_command_reports_bad_input_without_a_traceback(tmp_path, capsys):
    assert main(["template", str(tmp_path / "missing.dxf")]) == 2
    assert "missing.dxf: outline file not found" in capsys.readouterr().err


def test_demo_prints_every_metric(capsys):
    assert main(["demo", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    for label in ("‖ē‖", "flatness Φ", "pose error", "IoU", "MVE", "MKE", "one-sided CD"):
        assert label in out


def test_unknown_command_exits_with_usage():
    with pytest.raises(SystemExit):
        main(["fly"])


def test_view_tree_draws_the_tree_without_a_robot(tmp_path, capsys):
    assert main(["view-tree", "--out", str(tmp_path), "--no-vs"]) == 0
    out = capsys.readouterr().out
    assert "HasTimeElapsed" in out and "ServoPhase" not in out
    assert (tmp_path / "rtff_tree.dot").read_text().startswith("digraph")
    assert "RunCoarsePolicy" in (tmp_path / "rtff_tree.txt").read_text()
