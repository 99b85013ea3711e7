"""Checks shared by the commands' flags: bad numbers and unwritable output paths.

Numbers are refused by argparse with the flag's name; output paths are checked before any work
starts.

A value type here raises :class:`argparse.ArgumentTypeError`, so argparse prints
``rtff run: error: argument --timeout: must be a finite number > 0, got -1`` and exits with 2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path


def _number(kind: type, test: Callable[[float], bool], wanted: str) -> Callable[[str], float]:
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {wanted}, got {text!r}") from None
        if not (math.isfinite(value) and test(value)):
            raise argparse.ArgumentTypeError(f"must be {wanted}, got {text}")
        return value

    parse.__name__ = wanted  # argparse names the type in some messages
    return parse


finite = _number(float, lambda v: True, "a finite number")
positive = _number(float, lambda v: v > 0, "a finite number > 0")
non_negative = _number(float, lambda v: v >= 0, "a finite number >= 0")
fraction = _number(float, lambda v: 0 <= v <= 1, "a number in [0, 1]")
count = _number(int, lambda v: v >= 1, "an integer >= 1")
index = _number(int, lambda v: v >= 0, "an integer >= 0")


def _why_not(path: Path, error: OSError) -> str:
    """The reason a path cannot be written: a file where a folder must be, else the OS's word."""
    for parent in (path, *path.parents):
        if parent.exists():
            if not parent.is_dir() and parent != path:
                return f"{parent} is a file, not a folder"
            break
    return error.strerror or str(error)


def check_output_file(flag: str, path: Path) -> None:
    """Refuse a file ``flag`` names that cannot be written (its folder is made if missing).

    Raises:
        ValueError: names the flag, the path and the reason.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {path}: is a folder, not a file")
    existed = path.exists()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a"):
            pass
    except OSError as error:
        raise ValueError(f"{flag} {path}: cannot write there ({_why_not(path, error)})") from None
    if not existed:
        path.unlink()


def check_output_folder(flag: str, path: Path) -> None:
    """Refuse a folder ``flag`` names that cannot be made or written into.

    Raises:
        ValueError: names the flag, the path and the reason.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag} {path}: is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".rtff-write-check"
        probe.touch()
        probe.unlink()
    except OSError as error:
        raise ValueError(f"{flag} {path}: cannot write there ({_why_not(path, error)})") from None
