"""Every command's user errors: one line on stderr naming the flag, exit status 2, no traceback."""

import pytest

from app.cli import main
from app.config import SHIPPED_CHECKPOINT

PANEL = "perception/data/tshirt_front_panel.dxf"

BAD_NUMBERS = [
    (["run", "--timeout", "-1"], "argument --timeout: must be a finite number > 0, got -1"),
    (["run", "--seed", "-3"], "argument --seed: must be an integer >= 0, got -3"),
    (["run", "--scale", "0"], "argument --scale: must be a finite number > 0, got 0"),
    (["run", "--orientation", "nan"], "argument --orientation: must be a finite number, got nan"),
    (["run", "--target", "0", "x", "0"], "argument --target: must be a finite number, got 'x'"),
    (["evaluate", "--trials", "0"], "argument --trials: must be an integer >= 1, got 0"),
    (["evaluate", "--workers", "-1"], "argument --workers: must be an integer >= 1, got -1"),
    (["expert-trials", "--timeout", "-2"], "argument --timeout: must be a finite number > 0"),
    (["expert-trials", "--episodes", "-1"], "argument --episodes: must be an integer >= 0"),
    (["template", PANEL, "--vertices", "0"], "argument --vertices: must be an integer >= 1"),
    (["template", PANEL, "--scale", "inf"], "argument --scale: must be a finite number > 0"),
    (["demo", "--seed", "1.5"], "argument --seed: must be an integer >= 0, got '1.5'"),
    (["show-data", "d", "--count", "0"], "argument --count: must be an integer >= 1"),
    (["generate-data", "--out", "d", "--workers", "0"], "argument --workers: must be an"),
    (["generate-data", "--out", "d", "--material-widen", "-1"], "argument --material-widen:"),
    (["train-gat", "--epochs", "0"], "argument --epochs: must be an integer >= 1, got 0"),
    (["train-gat", "--lr=-1e-4"], "argument --lr: must be a finite number > 0"),
    (["eval-perception", "--levels", "2"], "argument --levels: must be a number in [0, 1], got 2"),
]


@pytest.mark.parametrize(("argv", "message"), BAD_NUMBERS)
def test_a_bad_number_is_refused_naming_the_flag(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.fixture
def blocked(tmp_path):
    """A path under a file: no folder can be made there."""
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    return blocker / "out"


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["run", "--estimator", "oracle", "--no-record", "--json", "{out}.json"], "--json"),
        (["run", "--estimator", "oracle", "--record", "{out}.rrd"], "--record"),
        (["evaluate", "--out", "{out}"], "--out"),
        (["template", PANEL, "--png", "{out}.png"], "--png"),
        (["view-tree", "--out", "{out}"], "--out"),
        (["show-data", "d", "--png", "{out}.png"], "--png"),
        (["generate-data", "--out", "{out}", "--test-size"], "--out"),
        (["train-gat", "--data", "d", "--out", "{out}"], "--out"),
        (["eval-perception", "--data", "d", "--checkpoint", "c", "--out", "{out}"], "--out"),
    ],
)
def test_an_unwritable_output_is_refused_before_the_work_starts(argv, flag, blocked, capsys):
    argv = [a.replace("{out}", str(blocked)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"rtff: error: {flag} {argv[argv.index(flag) + 1]}: cannot write there " + (
        f"({blocked.parent} is a file, not a folder)"
    )
    assert "\n" not in err


def test_an_output_folder_that_is_a_file_is_refused(tmp_path, capsys):
    path = tmp_path / "report"
    path.write_text("")
    assert main(["view-tree", "--out", str(path)]) == 2
    assert capsys.readouterr().err.strip() == f"rtff: error: --out {path}: is a file, not a folder"


def test_a_writable_output_is_left_as_it_was(tmp_path):
    from app.commands._arguments import check_output_file, check_output_folder

    new, kept = tmp_path / "new" / "summary.json", tmp_path / "kept.json"
    kept.write_text("{}")
    check_output_file("--json", new)
    check_output_file("--json", kept)
    assert not new.exists() and new.parent.is_dir() and kept.read_text() == "{}"
    check_output_folder("--out", tmp_path / "report")
    assert list((tmp_path / "report").iterdir()) == []


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (
            ["run", "--coarse", "dagger"],
            "--coarse (coarse.type): unknown kind 'dagger'; known: expert, mact",
        ),
        (["evaluate", "--coarse", "dagger"], "--coarse (coarse.type): unknown kind 'dagger'"),
        (["run", "--fabric", "silk"], "--fabric (cell.fabric): unknown material 'silk'"),
        (["run", "--set", "coarse.type=dagger"], "coarse.type: unknown kind 'dagger'"),
        (["run", "--timeout", "5", "--set", "task.timeout_s=-1"], "task: timeout_s must be"),
        (
            ["generate-data", "--out", "d", "--manipulations", "foo"],
            "--manipulations (manipulations): must be a non-empty subset of",
        ),
    ],
)
def test_a_config_error_names_the_flag_that_set_the_key(argv, line, capsys):
    assert main([*argv, "--no-record"] if argv[0] == "run" else argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"rtff: error: {line}") and "\n" not in err


PATTERN = "perception/data/tshirt_pattern_astm.dxf"


@pytest.mark.parametrize(
    ("panel", "hint"),
    [
        (
            ["--template", PATTERN, "--piece", "SLEEVE", "--size", "M"],
            f"fine-tune one for this panel (rtff generate-data --template {PATTERN} --piece "
            "SLEEVE --size M --out data/my_panel, then rtff train-gat --data data/my_panel",
        ),
        (["--scale", "0.8"], "(the same outline at another scale or vertex layout)"),
    ],
    ids=["another-panel", "another-scale"],
)
def test_a_panel_the_default_panels_checkpoint_does_not_cover_says_what_to_run(panel, hint, capsys):
    argv = ["run", *panel, "--estimator", "learned", "--checkpoint", str(SHIPPED_CHECKPOINT)]
    assert main([*argv, "--no-record", "--timeout", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert (
        "checkpoint gat_default.safetensors was trained for the panel 'tshirt_front_panel'" in err
    )
    assert hint in err and "--estimator oracle" in err
