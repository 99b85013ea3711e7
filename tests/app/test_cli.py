import subprocess
import sys

import pytest

from app.cli import build_parser, command_modules, main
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


COMMANDS = [
    "template",
    "demo",
    "evaluate",
    "run",
    "view-tree",
    "config",
    "generate-data",
    "show-data",
    "train-gat",
    "eval-perception",
    "expert-trials",
]


def test_every_command_module_is_one_command_in_its_order():
    modules = command_modules()
    assert [m.NAME for m in modules] == COMMANDS
    assert [m.ORDER for m in modules] == sorted(m.ORDER for m in modules)
    for module in modules:
        assert module.HELP and "\n" not in module.HELP and module.DESCRIPTION
        assert callable(module.add_arguments) and callable(module.run)
    listing = build_parser().format_help()
    assert [name for name in COMMANDS if f"    {name}" in listing] == COMMANDS


def test_listing_the_commands_imports_no_library_behind_them():
    probe = (
        "import sys; from app.cli import build_parser; build_parser().format_help(); "
        "print(sorted(m for m in ('torch', 'rerun', 'app.config', 'app.config_files', "
        "'hardware.sim.world', 'py_trees') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_config_without_an_action_exits_with_usage(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["config"])
    assert stopped.value.code == 2
    assert "rtff config: error" in capsys.readouterr().err


def test_template_lists_the_pieces_of_a_pattern_file_and_meshes_one(tmp_path, capsys):
    from pattern_files import tee_pattern

    path = tee_pattern(tmp_path / "tee.dxf")
    assert main(["template", str(path), "--list"]) == 0
    listing = capsys.readouterr().out
    assert "6 piece(s)" in listing and listing.count("FRONT") == 3
    assert main(["template", str(path)]) == 2  # several pieces: which one?
    assert "choose one with --piece: FRONT (S, M, L), SLEEVE (S, M, L)" in capsys.readouterr().err
    mesh = tmp_path / "front.obj"
    png = tmp_path / "front.png"
    args = ["template", str(path), "--piece", "FRONT", "--size", "L", "--mesh", str(mesh)]
    assert main([*args, "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "piece          FRONT (L): unfolded, grain up, 6 notches, 2 drill holes" in out
    assert mesh.is_file() and (tmp_path / "front.template.json").is_file()
    assert main(["template", str(default_panel_path()), "--list"]) == 2
    assert "no pattern piece" in capsys.readouterr().err
