"""The ``rtff`` commands: one module per command, each a thin parse -> config -> library call.

A command registers itself by existing: :func:`app.cli.build_parser` finds every module of this
package whose name does not start with ``_`` (:func:`pkgutil.iter_modules`) and lists them by
their ``ORDER``. A command module defines, at module level:

- ``NAME``: the command's name (``rtff NAME``);
- ``ORDER``: an int, its place in the command list of ``rtff --help`` (ascending);
- ``HELP``: one line for the command list;
- ``DESCRIPTION``: the paragraph at the top of ``rtff NAME --help``;
- ``add_arguments(parser: argparse.ArgumentParser) -> None``: its flags (a command with
  sub-actions, such as ``rtff config show``, builds its own sub-parsers here);
- ``run(args: argparse.Namespace) -> int``: what it does; the exit status.

Importing a command module is cheap (it is imported for every ``rtff --help``): the library it
calls, and anything heavy (torch, the simulator, rerun, the config tree), is imported inside
``add_arguments`` or ``run``. ``add_arguments`` runs only when the command itself is parsed.
"""
