"""``rtff teleop``: drive the simulated cell by hand on the wall clock (keyboard or two SpaceMice).

The session's config tree is :class:`app.teleop.TeleopSessionConfig`: ``run`` is the run config
(``--config``, as for ``rtff run``), ``teleop`` the device and its mapping; ``--set`` changes
either (``--set teleop.mapping.max_force_n=6``, ``--set run.cell.fabric=cotton_light``).
The keyboard is the default device, as it needs nothing installed; ``--spacemouse`` takes two
SpaceMice (``pip install 'rtff[spacemouse]'``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

from app.commands._arguments import add_estimator_arguments, add_no_progress, add_timeout, index
from hardware.teleop.keymap import LAYOUT

NAME = "teleop"
ORDER = 45
HELP = "drive the simulated cell by teleoperation (keyboard or two SpaceMice) on the wall clock"
DESCRIPTION = (
    "The wrinkled start and a target as for rtff run; each pad follows the operator's twist and "
    "press force through the same safety filter, smoothers and Safety branch as a policy, paced "
    "at the control rate (20 Hz) on the wall clock, with a live status line (pad forces, ‖ē‖ and "
    "Φ, from the true mesh in simulation). Esc or ctrl-c ends the session with both pads lifted."
)
EXAMPLES = """\
rtff teleop                                  # the keyboard (the layout above)
rtff teleop --spacemouse                     # two SpaceMice: left and right pad
rtff teleop --spacemouse --list              # list the connected SpaceMice
rtff teleop --spacemouse --set teleop.device.left=SERIAL1 --set teleop.device.right=SERIAL2
rtff teleop --keyboard --seed 3 --timeout 300 --estimator oracle
rtff teleop --keyboard --keys session.keys   # replay a key script (TIME KEY [HOLD] per line)
rtff teleop --set teleop.mapping.release=lift --set teleop.mapping.max_force_n=6
"""
NOTES = LAYOUT
_LOG_PERIOD_S = 1.0

SHORTCUTS = {
    "seed": "run.task.seed",
    "timeout": "run.task.timeout_s",
    "fabric": "run.cell.fabric",
    "keys": "teleop.device.script",
}
"""Flag -> key of :class:`app.teleop.TeleopSessionConfig` it stands for."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtff teleop``."""
    from app.config_files import add_config_arguments

    add_config_arguments(
        parser,
        config_help="run config YAML file, the run section (default: the packaged "
        "app/configs/default.yaml)",
        set_help="override one key of the session's config, e.g. --set "
        "teleop.mapping.max_linear_speed=0.05 or --set run.cell.fabric=cotton_light "
        "(repeatable; after the flags)",
    )
    device = parser.add_mutually_exclusive_group()
    device.add_argument(
        "--keyboard",
        dest="device",
        action="store_const",
        const="keyboard",
        help="teleop.device.type=keyboard: the terminal's keys (the default; layout below)",
    )
    device.add_argument(
        "--spacemouse",
        dest="device",
        action="store_const",
        const="spacemouse",
        help="teleop.device.type=spacemouse: two SpaceMice, the first (or teleop.device.left) "
        "for the left pad",
    )
    parser.add_argument(
        "--list", action="store_true", help="with --spacemouse: list the SpaceMice and exit"
    )
    parser.add_argument(
        "--keys",
        type=Path,
        metavar="FILE",
        help="teleop.device.script: replay this key script instead of reading the terminal "
        "(keyboard; lines TIME KEY [HOLD])",
    )
    parser.add_argument("--seed", type=index, help="run.task.seed: start and target (default: 0)")
    add_timeout(parser, "run.task.timeout_s: the session's length, s (default: the config's, 180)")
    parser.add_argument("--fabric", help="run.cell.fabric: material preset or YAML file")
    add_estimator_arguments(parser)
    add_no_progress(parser, "the live status line (the summary is still printed)")


def config_from_arguments(args: argparse.Namespace):
    """The session config of parsed ``rtff teleop`` arguments (run file, flags, then ``--set``).

    Returns:
        The :class:`app.teleop.TeleopSessionConfig`.
    """
    from app.commands._arguments import estimator_overrides
    from app.config_files import config_from_arguments as resolve
    from app.config_files import flag_names, given_flags, load_config
    from app.teleop import TeleopSessionConfig

    run = load_config(args.config)
    base = TeleopSessionConfig(run=run)
    shortcuts = [("teleop.device.type", args.device or "keyboard")]
    shortcuts += given_flags(args, SHORTCUTS)
    shortcuts += [
        ("run." + key, value) for key, value in estimator_overrides(args.estimator, args.checkpoint)
    ]
    without_file = argparse.Namespace(**{**vars(args), "config": None})
    return resolve(
        without_file,
        shortcuts,
        root=TeleopSessionConfig,
        packaged=None,
        base=base,
        flags={**flag_names(SHORTCUTS), "teleop.device.type": "--keyboard/--spacemouse"},
    )


class StatusLine:
    """The live status: one rewritten line on a terminal, else a line each second of cell time.

    Args:
        stream: where to write.
    """

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.live = stream.isatty()
        self._next = 0.0

    def __call__(self, status) -> None:
        """Show one tick's :class:`app.teleop.TeleopStatus`."""
        text = status.line()
        if self.live:
            self.stream.write("\r" + text[:150].ljust(150))
            self.stream.flush()
        elif status.time_s >= self._next - 1e-9:
            print(text, file=self.stream)
            self._next = status.time_s + _LOG_PERIOD_S

    def close(self) -> None:
        """End the live line."""
        if self.live:
            self.stream.write("\n")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    """Run ``rtff teleop`` from parsed arguments; prints the controls, the status and a summary."""
    from app.teleop import run_teleop

    if args.list:
        return _list_spacemice(args)
    config = config_from_arguments(args)
    line = StatusLine(sys.stdout)
    try:
        summary = run_teleop(
            config,
            on_status=None if args.no_progress else line,
            on_start=lambda text: print(text, flush=True),
        )
    finally:
        line.close()
    timing = summary.timing
    print(
        f"session ended   {summary.ended_by} after {summary.ticks} ticks "
        f"({summary.sim_time_s:.1f} s); pads {'lifted' if summary.lifted else 'NOT seen lifted'}"
    )
    if timing is not None:
        print(
            f"control loop    {timing.periods} periods, {timing.overruns} overran "
            f"(worst by {timing.worst_overrun_s * 1e3:.1f} ms), p99 tick "
            f"{timing.p99_tick_s * 1e3:.1f} ms"
        )
    if summary.final is not None:
        print(f"last status     {summary.final.line()}")
    return 0


def _list_spacemice(args: argparse.Namespace) -> int:
    from hardware.real.spacemouse.device import list_spacemice

    if args.device != "spacemouse":
        raise ValueError("--list lists SpaceMice: give it with --spacemouse")
    found = list_spacemice()
    for info in found:
        print(info)
    print(f"{len(found)} SpaceMice connected")
    return 0
