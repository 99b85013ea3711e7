"""``rtff teleop`` on the simulated cell, driven on the wall clock by scripted key streams."""

from dataclasses import replace

import numpy as np
import pytest

from app.cli import main
from app.config_files import load_config
from app.runtime import WallClock
from app.teleop import TeleopConfig, TeleopSessionConfig, run_teleop
from hardware.teleop.keyboard import KeyboardConfig

SMALL = [
    "--estimator",
    "oracle",
    "--set",
    "run.cell.camera.width=160",
    "--set",
    "run.cell.camera.height=120",
]


def session(script, **mapping) -> TeleopSessionConfig:
    run = load_config(overrides=[("estimator.type", "oracle")])
    camera = replace(run.cell.camera, width=160, height=120)
    run = replace(run, cell=replace(run.cell, camera=camera))
    teleop = TeleopConfig(device=KeyboardConfig(script=script))
    return TeleopSessionConfig(run=run, teleop=teleop)


def test_the_keys_drive_the_pads_and_a_press_reaches_its_force(tmp_path):
    script = tmp_path / "drive.keys"
    # deadman on; the left pad to +x at full speed; the right pad presses at level 0.4 (4 N)
    script.write_text("0 tab\n0.2 D 1.5\n0.2 m\n3.2 esc\n")
    statuses = []
    told = []
    summary = run_teleop(session(script), on_status=statuses.append, on_start=told.append)
    assert summary.ended_by == "quit" and summary.lifted
    assert summary.timing.periods >= summary.ticks > 0
    assert "tab" in told[0] and "target" in told[0]
    left = np.array([s.pad_xy_m[0] for s in statuses])
    right = np.array([s.pad_xy_m[1] for s in statuses])
    assert left[:, 0].max() - left[0, 0] > 0.03  # moved along +x ...
    assert np.abs(left[:, 1] - left[0, 1]).max() < 0.005  # ... and only along x
    assert np.abs(right - right[0]).max() < 0.005  # the right pad pressed in place
    forces = np.array([s.force_n[1] for s in statuses])
    assert all(s.desired_force_n[1] == pytest.approx(4.0) for s in statuses[-5:])
    assert abs(forces[-5:].mean() - 4.0) < 0.5  # the press settled on its set-point
    assert max(s.force_n[0] for s in statuses) < 0.5  # the left pad never pressed
    assert all(s.source == "truth" and np.isfinite(s.error_m) for s in statuses)


class OverrunningClock:
    """A wall clock on which every tick takes three control periods (a heavily loaded machine)."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        self.now += 0.075  # read twice a tick: 0.15 s per 0.05 s period
        return self.now


def test_a_key_script_runs_on_control_time_however_late_the_ticks_are(tmp_path):
    script = tmp_path / "replay.keys"
    script.write_text("0 tab\n0.2 D 0.6\n0.2 m\n1.0 esc\n")
    on_time, late = [], []
    run_teleop(session(script), on_status=on_time.append)
    slow = WallClock(0.05, clock=OverrunningClock(), sleep=lambda seconds: None)
    summary = run_teleop(session(script), on_status=late.append, wall_clock=slow)
    assert summary.timing.overruns == summary.timing.periods > 0  # every period overran
    # esc at 1.0 s of control time is tick 20 in both, though 3 s of wall time passed here
    assert summary.ticks == len(late) == len(on_time) == 20
    assert on_time[-1].desired_force_n == late[-1].desired_force_n == (0.0, 4.0)


def test_without_the_deadman_nothing_moves(tmp_path):
    script = tmp_path / "no_deadman.keys"
    script.write_text("0.2 D 0.8\n0.2 m\n1.2 esc\n")
    statuses = []
    summary = run_teleop(session(script), on_status=statuses.append)
    assert summary.ended_by == "quit"
    pads = np.array([s.pad_xy_m for s in statuses])
    assert np.abs(pads - pads[0]).max() < 1e-3
    assert max(s.force_n[1] for s in statuses) < 0.5


def test_rtff_teleop_keyboard_runs_a_session_from_a_key_script(tmp_path, capsys):
    script = tmp_path / "quick.keys"
    script.write_text("0 tab\n0 m\n1.0 esc\n")
    assert main(["teleop", "--keyboard", "--keys", str(script), *SMALL]) == 0
    out = capsys.readouterr().out
    assert "deadman on/off" in out  # the layout is printed at the start
    assert "session ended   quit" in out and "pads lifted" in out
    assert "control loop" in out and "deadman LR" in out  # the status lines


def test_rtff_teleop_help_shows_the_keyboard_layout(capsys):
    with pytest.raises(SystemExit):
        main(["teleop", "--keyboard", "--help"])
    out = capsys.readouterr().out
    assert "keyboard layout" in out and "w/s +y/-y" in out and "esc" in out


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--set", "teleop.mapping.max_force_n=30"], "max_force_n (30.0) must not exceed"),
        (["--set", "teleop.mapping.release=drop"], "release must be one of"),
        (["--keys", "missing.keys"], "key script missing.keys does not exist"),
        (["--list"], "--list lists SpaceMice: give it with --spacemouse"),
    ],
)
def test_bad_sessions_are_refused_in_one_line(flags, message, capsys):
    assert main(["teleop", *SMALL, *flags]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and message in error
