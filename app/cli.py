"""The ``rtff`` command line: one sub-command per module of :mod:`app.commands`.

The commands are found, not listed: every module of :mod:`app.commands` whose name does not
start with ``_`` is one (see that package for what a command module defines), and ``rtff --help``
lists them by their ``ORDER``. A command's flags are added only when that command is parsed, so
``rtff --help`` imports the command modules and nothing they call. Every command's help shows
the flags' defaults (:class:`HelpFormatter`) and ends with the module's ``EXAMPLES``.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import textwrap
from collections.abc import Sequence
from types import ModuleType

import app.commands
from perception.outline import OutlineError

DESCRIPTION = "Random-to-Target Fabric Flattening with a dual-arm robot."


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each flag's default where there is one to show; keeps the examples as written.

    No default is added for a flag whose help already names one, nor for a default of None, a
    boolean, an empty list or :data:`argparse.SUPPRESS` (a switch, or a flag whose default comes
    from the config). A text with line breaks (the examples) is kept line for line; one without
    is wrapped.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        default = action.default
        if (
            default is None
            or default is argparse.SUPPRESS
            or isinstance(default, bool)
            or default == []
            or "(default" in (action.help or "")
        ):
            return action.help
        return super()._get_help_string(action)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text:
            return textwrap.indent(text, indent)
        return super()._fill_text(text, width, indent)


def examples_epilog(module: ModuleType) -> str | None:
    """The end of a command's help: its module's ``NOTES``, then ``EXAMPLES`` under ``examples:``.

    Either may be missing; None when both are.
    """
    parts = []
    notes = getattr(module, "NOTES", None)
    if notes:
        parts.append(textwrap.dedent(notes).strip("\n") + "\n")
    examples = getattr(module, "EXAMPLES", None)
    if examples:
        body = textwrap.indent(textwrap.dedent(examples).strip("\n"), "  ")
        parts.append("examples:\n" + body + "\n")
    return "\n".join(parts) or None


def version_line() -> str:
    """``rtff <version>``; in a git checkout also the commit and whether it has changes."""
    from perception.provenance import code_version

    code = code_version()
    line = f"rtff {code['version'] or 'unknown'}"
    if code["commit"]:
        changes = ", with uncommitted changes" if code["dirty"] else ""
        line += f" (commit {code['commit'][:12]}{changes})"
    return line


class _VersionAction(argparse.Action):
    """``--version``: print :func:`version_line` and exit (git is asked only when it is given)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kwargs) -> None:
        super().__init__(option_strings, dest=dest, default=argparse.SUPPRESS, nargs=0, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(version_line())
        parser.exit()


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
    parser.add_argument(
        "--version",
        action=_VersionAction,
        help="print the version (and, in a git checkout, the commit) and exit",
    )
    commands = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_CommandParser
    )
    for module in command_modules():
        command = commands.add_parser(
            module.NAME,
            help=module.HELP,
            description=module.DESCRIPTION,
            epilog=examples_epilog(module),
            formatter_class=HelpFormatter,
            command=module,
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
