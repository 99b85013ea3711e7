import argparse
import io
import re
import shlex
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from app.cli import HelpFormatter, build_parser, command_modules, main, version_line
from app.commands.run import ProgressLine
from app.config import DEFAULT_VIEWER_URL, SPAWN_VIEWER, RunConfig
from app.evaluation.harness import run_variants
from app.evaluation.variants import Variant
from app.run_episode import EpisodeProgress, TracePoint
from app.task import TargetPose, Trial
from perception.estimator import OracleConfig
from perception.provenance import code_version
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
    "teleop",
    "view-tree",
    "config",
    "calibrate-camera",
    "generate-data",
    "collect-demos",
    "show-data",
    "train-gat",
    "train-mact",
    "eval-perception",
    "estimate",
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


def command_parser(name):
    """The parser of ``rtff NAME`` as :func:`build_parser` makes it, its flags added."""
    (commands,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    parser = commands.choices[name]
    parser.format_help()  # adds the command's flags
    return parser


def every_parser():
    """``(name, parser)`` of every command and of every action of a command (``config show``)."""
    for module in command_modules():
        parser = command_parser(module.NAME)
        yield module.NAME, parser
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield f"{module.NAME} {name}", sub


def example_lines(help_text):
    """The command lines under ``examples:`` of a help text, continuations joined."""
    section = help_text.split("\nexamples:\n", 1)[1]
    return [
        shlex.split(line, comments=True)
        for line in section.replace("\\\n", " ").splitlines()
        if line.strip()
    ]


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_help_ends_with_examples_that_parse(name):
    help_text = command_parser(name).format_help()
    assert "\nexamples:\n  rtff " in help_text
    lines = example_lines(help_text)
    assert len(lines) >= 2 and all(line[0] == "rtff" for line in lines)
    for line in lines:
        argv = line[1 : line.index(">")] if ">" in line else line[1:]
        args = build_parser().parse_args(argv)  # an example that no longer parses exits here
        assert args.command == argv[0]


def test_the_help_shows_each_default_once_and_no_empty_ones():
    shown = 0
    for name, parser in every_parser():
        assert isinstance(parser._get_formatter(), HelpFormatter), name
        for action in parser._actions:
            if not action.help or action.help is argparse.SUPPRESS:
                continue
            text = parser._get_formatter()._expand_help(action)
            assert text.count("(default") <= 1, (name, text)
            for empty in ("None", "False", "True", "[]"):
                assert f"(default: {empty})" not in text, (name, text)
            default = action.default
            if default not in (None, argparse.SUPPRESS, []) and not isinstance(default, bool):
                assert "(default" in text, (name, text)
                shown += 1
    assert shown >= 10
    help_text = " ".join(command_parser("evaluate").format_help().split())
    assert "trials per variant (default: 20)" in help_text
    assert "report folder (default: runs/evaluate)" in help_text


def test_a_text_with_line_breaks_is_kept_and_one_without_is_wrapped():
    formatter = HelpFormatter("rtff", width=40)
    assert formatter._fill_text("a  b\n  c # d\n", 40, "") == "a  b\n  c # d\n"
    assert formatter._fill_text("word " * 20, 40, "").count("\n") >= 2


INTERNAL_NOTES = re.compile(r"issue \d+|\bTODO\b|\bFIXME\b|\bmeasured\b|\bcommit [0-9a-f]{7}")


def test_no_help_text_carries_internal_notes():
    for module in command_modules():
        for text in (module.HELP, module.DESCRIPTION, getattr(module, "EXAMPLES", "")):
            assert not INTERNAL_NOTES.search(text), (module.NAME, text)
    for name, parser in every_parser():
        for action in parser._actions:
            assert not INTERNAL_NOTES.search(action.help or ""), (name, action.help)


def test_version_prints_the_package_version_and_the_commit(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["--version"])
    assert stopped.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out == version_line() and out.startswith(f"rtff {metadata.version('rtff')}")
    commit = code_version()["commit"]
    assert commit is None or f"(commit {commit[:12]}" in out


PROGRESS = {
    "run": [],
    "evaluate": [],
    "generate-data": ["--out", "d"],
    "train-gat": ["--data", "d", "--out", "o"],
}
"""The commands that show progress, with the flags they require."""


@pytest.mark.parametrize(("name", "required"), PROGRESS.items())
def test_no_progress_is_taken_by_every_command_that_shows_progress(name, required):
    assert not build_parser().parse_args([name, *required]).no_progress
    assert build_parser().parse_args([name, *required, "--no-progress"]).no_progress
    assert "--no-progress" in command_parser(name).format_help()


def fake_progress(time_s, snapshot=None):
    point = TracePoint(time_s, 0.0123, 0.9, "coarse")
    return EpisodeProgress(point, None, "RunCoarsePolicy", "", snapshot)


def test_the_run_progress_line_shows_mm_and_no_progress_leaves_only_the_tree():
    shown, hidden = io.StringIO(), io.StringIO()
    ProgressLine(shown)(fake_progress(0.0))
    assert "‖ē‖=  12.3 mm" in shown.getvalue()
    line = ProgressLine(hidden, show_line=False)
    line(fake_progress(0.0))
    line(fake_progress(0.05, snapshot="[-] RTFF"))
    line.close()
    assert hidden.getvalue() == "[-] RTFF\n"


def test_the_trials_progress_bar_shows_the_mean_error_in_mm(capsys):
    trial = Trial(0, 0.0, 0, TargetPose(0.0, 0.0, 0.0))
    variant = Variant("Full", RunConfig(estimator=OracleConfig()))

    def trial_runner(job):
        return {"variant": job.variant.name, "terminal_error_m": 0.0123, "failed": False}

    run_variants([variant], [trial], 0, trial_runner=trial_runner)
    assert "mean_error=12.3 mm" in capsys.readouterr().err


def test_evaluate_and_run_default_to_the_same_estimator():
    from app.commands import evaluate
    from app.commands import run as run_command

    evaluate_args = build_parser().parse_args(["evaluate"])
    run_args = build_parser().parse_args(["run"])
    assert evaluate_args.estimator == run_args.estimator == "auto"
    assert evaluate.config_of(evaluate_args).estimator == run_command.config_of(run_args).estimator
    oracle = build_parser().parse_args(["evaluate", "--estimator", "oracle"])
    assert isinstance(evaluate.config_of(oracle).estimator, OracleConfig)


def run_config(*flags):
    from app.commands.run import config_of

    return config_of(build_parser().parse_args(["run", *flags]))


def test_spawn_and_connect_set_the_recording_viewer():
    from app.commands.run import shortcut_overrides

    def viewer(*flags):
        pairs = shortcut_overrides(build_parser().parse_args(["run", *flags]))
        return [value for key, value in pairs if key == "recording.viewer"]

    assert viewer() == []
    assert viewer("--spawn") == [SPAWN_VIEWER]
    assert viewer("--connect") == [DEFAULT_VIEWER_URL]
    assert viewer("--connect", "rerun+http://10.0.0.2:9876/proxy", "--seed", "2") == [
        "rerun+http://10.0.0.2:9876/proxy"
    ]
    assert run_config("--spawn").recording.viewer == SPAWN_VIEWER
    assert run_config().recording.viewer is None


def test_spawn_and_connect_exclude_each_other_and_a_bad_url_names_the_flags(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["run", "--spawn", "--connect"])
    assert stopped.value.code == 2
    assert "argument --connect: not allowed with argument --spawn" in capsys.readouterr().err
    assert main(["config", "show", "--connect", "http://example.org"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rtff: error: --spawn/--connect (recording.viewer): must be 'spawn'")


def test_record_takes_an_optional_path_in_run_and_is_a_switch_in_evaluate(tmp_path, capsys):
    assert run_config("--seed", "4").recording.path == Path("runs/episode_seed4.rrd")
    assert run_config("--seed", "4", "--record").recording.path == Path("runs/episode_seed4.rrd")
    assert run_config("--record", str(tmp_path / "a.rrd")).recording.path == tmp_path / "a.rrd"
    assert run_config("--no-record").recording.path is None
    assert main(["config", "show", "--record", "--set", "recording.path=null"]) == 2
    assert "--record: the config names no recording file" in capsys.readouterr().err
    parse = build_parser().parse_args
    assert [parse(["evaluate", *f]).record for f in ([], ["--record"], ["--no-record"])] == [
        False,
        True,
        False,
    ]
    with pytest.raises(SystemExit):
        parse(["evaluate", "--record", "--no-record"])


def test_timeout_is_the_time_limit_of_every_command_that_has_one():
    from app.commands import train_gat

    parse = build_parser().parse_args
    assert parse(["run", "--timeout", "20"]).timeout == 20.0
    assert parse(["evaluate", "--timeout", "20"]).timeout == 20.0
    assert parse(["expert-trials"]).timeout == 90.0
    args = parse(["train-gat", "--data", "d", "--out", "o", "--timeout", "90"])
    assert train_gat.config_of(args).max_minutes == 1.5
    for name in ("run", "evaluate", "expert-trials", "train-gat"):
        assert "--timeout S " in command_parser(name).format_help()


def test_output_folders_are_out_and_single_files_are_named_by_what_they_hold():
    for name, parser in every_parser():
        for action in parser._actions:
            if "--out" in action.option_strings:
                assert action.metavar in ("DIR", None), name
                assert "file" not in action.help.lower() and "png" not in action.help.lower()
    assert build_parser().parse_args(["show-data", "d", "--png", "s.png"]).png == Path("s.png")


def _same(stated, value):
    if isinstance(value, (tuple, list)):
        items = stated.removeprefix("all of ").split()
        return len(items) == len(value) and all(map(_same, items, value))
    if isinstance(value, (int, float)):
        return float(stated) == value
    return stated == str(value)


def test_the_defaults_a_help_states_are_the_configs():
    from app.commands import eval_perception, generate_data, train_gat
    from app.synthetic_data import GenerateDataConfig
    from perception.gat.evaluation import EvalConfig
    from perception.gat.training import TrainConfig

    configs = {
        train_gat: TrainConfig(data=Path("d"), out=Path("o")),
        eval_perception: EvalConfig(data=Path("d"), checkpoint=Path("c")),
        generate_data: GenerateDataConfig(),
    }
    checked = 0
    for module, config in configs.items():
        parser = argparse.ArgumentParser()
        module.add_arguments(parser)
        for action in parser._actions:
            stated = re.search(r"\(default: ([^,;)]+)", action.help or "")
            if stated is None or action.dest not in module.SHORTCUTS:
                continue
            value = config
            for part in module.SHORTCUTS[action.dest].split("."):
                value = getattr(value, part)
            assert _same(stated.group(1), value), (module.NAME, action.dest, value)
            checked += 1
    assert checked >= 20
