"""``rtff config``: work with the config tree; ``rtff config show`` prints the resolved config.

``show`` takes the flags of ``rtff run`` (:mod:`app.commands.run`) and prints, as YAML, the config
that ``rtff run`` with the same flags would use.
"""

from __future__ import annotations

import argparse

NAME = "config"
ORDER = 60
HELP = "show the resolved config tree"
DESCRIPTION = "Work with the config tree every command is built from."
EXAMPLES = """\
rtff config show                            # the config plain rtff run uses
rtff config show --estimator oracle --seed 3 --no-vs
rtff config show --config my_cell.yaml --set task.timeout_s=60 > resolved.yaml
rtff run --config resolved.yaml             # the same run again
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The actions of ``rtff config`` and their flags."""
    from app.commands import run as run_command

    actions = parser.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    show_parser = actions.add_parser(
        "show",
        help="print the resolved config (file, shortcut flags and --set overrides) as YAML",
        description="Print the config a run would use: the file of --config (default: the "
        "packaged default.yaml), then the shortcut flags of rtff run, then --set overrides.",
        epilog=parser.epilog,
        formatter_class=parser.formatter_class,
    )
    run_command.add_arguments(show_parser)


def show(args: argparse.Namespace) -> int:
    """Print the resolved config of ``rtff run``'s flags as YAML."""
    from app.commands.run import config_of
    from app.config_files import dump

    print(dump(config_of(args)), end="")
    return 0


ACTIONS = {"show": show}
"""The action of each ``rtff config ACTION``."""


def run(args: argparse.Namespace) -> int:
    """Run the chosen action."""
    return ACTIONS[args.config_command](args)
