"""The ``rtff`` command line: one sub-command per module of :mod:`app.commands`.

The commands are found, not listed: every module of :mod:`app.commands` whose name does not
start with ``_`` is one (see that package for what a command module defines), and ``rtff --help``
lists them by their ``ORDER``. A command's flags are added only when that command is parsed, so
``rtff --help`` imports the command modules and nothing they call.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from types import ModuleType

import app.commands
from perception.outline import OutlineError

DESCRIPTION = "Random-to-Target Fabric Flattening with a dual-arm robot."


def command_modules() -> list[ModuleType]:
    """The command modules of :mod:`app.commands`, sorted by their ``ORDER`` (then ``NAME``)."""
    modules = [
        importlib.import_module(f"{app.commands.__name__}.{info.name}")
        for info in pkgutil.iter_modules(app.commands.__path__)
        if not info.name.startswith("_")
    ]
    return sorted(modules, key=lambda module: (module.ORDER, module.NAME))


class _CommandParser(argparse.ArgumentParser):
    """A command's parser; its flags are added by ``add_arguments`` when it is first used.

    Args:
        command: the command module whose ``add_arguments`` adds the flags (None: none to add).
    """

    def __init__(self, *args, command: ModuleType | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._pending = command

    def _add_pending_arguments(self) -> None:
        if self._pending is not None:
            command, self._pending = self._pending, None
            command.add_arguments(self)

    def parse_known_args(self, args=None, namespace=None):  # noqa: D102
        self._add_pending_arguments()
        return super().parse_known_args(args, namespace)

    def format_usage(self) -> str:  # noqa: D102
        self._add_pending_arguments()
        return super().format_usage()

    def format_help(self) -> str:  # noqa: D102
        self._add_pending_arguments()
        return super().format_help()


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``rtff`` command."""
    parser = argparse.ArgumentParser(prog="rtff", description=DESCRIPTION)
    commands = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_CommandParser
    )
    for module in command_modules():
        command = commands.add_parser(
            module.NAME, help=module.HELP, description=module.DESCRIPTION, command=module
        )
        command.set_defaults(handler=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rtff`` console script."""
    from app.plugins import PluginError

    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except (OutlineError, FileNotFoundError, ValueError, PluginError, ConnectionError) as error:
        print(f"rtff: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # the command's own clean-up (a cell lifting its pads) has run
        print("rtff: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
