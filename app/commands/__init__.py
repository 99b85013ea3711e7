"""The ``rtff`` commands: one module per command, each a thin parse -> config -> library call.

A command registers itself by existing: :func:`app.cli.build_parser` finds every module of this
package whose name does not start with ``_`` (:func:`pkgutil.iter_modules`) and lists them by
their ``ORDER``. A command module defines, at module level:

- ``NAME``: the command's name (``rtff NAME``);
- ``ORDER``: an int, its place in the command list of ``rtff --help`` (ascending);
- ``HELP``: one line for the command list;
- ``DESCRIPTION``: the paragraph at the top of ``rtff NAME --help``;
- ``EXAMPLES``: command lines (one per line, ``#`` comments beside them), shown under
  ``examples:`` at the end of ``rtff NAME --help``;
- ``NOTES`` (optional): text kept as written, shown before the examples (a key layout);
- ``add_arguments(parser: argparse.ArgumentParser) -> None``: its flags (a command with
  sub-actions, such as ``rtff config show``, builds its own sub-parsers here);
- ``run(args: argparse.Namespace) -> int``: what it does; the exit status.

Importing a command module is cheap (it is imported for every ``rtff --help``): the library it
calls, and anything heavy (torch, the simulator, rerun, the config tree), is imported inside
``add_arguments`` or ``run``. ``add_arguments`` runs only when the command itself is parsed.

The flags keep one naming scheme (shared ones in :mod:`app.commands._arguments`): ``--out DIR``
is an output folder; a single output file is named by what it holds (``--json``, ``--png``,
``--mesh``, ``--record`` for a rerun recording, with ``--no-record``); ``--timeout S`` is a time
limit in seconds; ``--no-progress`` hides a progress display. The help shows each flag's default
(:class:`app.cli.HelpFormatter`), so a help text names a default only where argparse has none
(the config's value stands) or where words say it better than the value (the shipped panel).
"""
