"""Flags and checks shared by the commands: numbers, output paths, progress, time limits.

Numbers are refused by argparse with the flag's name; output paths are checked before any work
starts. The shared flags keep one spelling across the commands: ``--no-progress`` hides a
command's progress display, ``--timeout S`` is a time limit in seconds, and ``--estimator`` /
``--checkpoint`` choose the estimator of ``rtff run`` and ``rtff evaluate`` alike.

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

ESTIMATOR_CHOICES = ("auto", "oracle", "learned")
"""The values of ``--estimator``; ``auto`` is the default of every command that takes it."""


def add_no_progress(parser: argparse.ArgumentParser, display: str) -> None:
    """``--no-progress``: hide ``display`` (e.g. "the progress bar") and print only the results."""
    parser.add_argument("--no-progress", action="store_true", help=f"hide {display}")


def add_workers(parser: argparse.ArgumentParser, config_key: str | None = "workers") -> None:
    """``--workers``: worker processes, or the CPUs of a local Ray instance (``--executor ray``).

    Args:
        parser: the command's parser.
        config_key: the config key the flag sets, named first in its help (None: no key).
    """
    key = f"{config_key}: " if config_key else ""
    parser.add_argument(
        "--workers",
        type=count,
        help=f"{key}worker processes (default: 1; --executor ray: CPUs of its local instance, "
        "default every core)",
    )


def add_timeout(
    parser: argparse.ArgumentParser, help_text: str, default: float | None = None
) -> None:
    """``--timeout S``: a time limit in seconds; ``help_text`` says of what, on which clock."""
    parser.add_argument("--timeout", type=positive, default=default, metavar="S", help=help_text)


def add_estimator_arguments(parser: argparse.ArgumentParser) -> None:
    """``--estimator`` and ``--checkpoint`` (see :func:`estimator_overrides`)."""
    parser.add_argument(
        "--estimator",
        choices=ESTIMATOR_CHOICES,
        default="auto",
        help="estimator.type: auto keeps the config's (the packaged config's is the learned "
        "one) while the shipped checkpoint is present or --checkpoint names one, else takes the "
        "oracle (the simulator's true mesh)",
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        metavar="PATH",
        help="estimator.checkpoint: MeshGAT .safetensors of the learned estimator (default: the "
        "shipped perception/checkpoints/gat_default.safetensors for the default panel, "
        "gat_any.safetensors, which serves any panel, for any other)",
    )


def estimator_overrides(
    estimator: str, checkpoint: Path | None, shipped: Path | None = None
) -> list[tuple[str, object]]:
    """The overrides of ``--estimator`` and ``--checkpoint``.

    ``auto`` keeps the config's estimator when a checkpoint is given or the shipped one
    (``shipped``, default :data:`app.config.SHIPPED_CHECKPOINT`) exists, else it is the oracle;
    ``learned`` and ``oracle`` set the type.
    """
    if shipped is None:
        from app.config import SHIPPED_CHECKPOINT

        shipped = SHIPPED_CHECKPOINT
    overrides: list[tuple[str, object]] = []
    if estimator == "auto" and checkpoint is None and not shipped.is_file():
        estimator = "oracle"
    if estimator != "auto":
        overrides.append(("estimator.type", estimator))
    if checkpoint is not None and estimator != "oracle":
        overrides.append(("estimator.checkpoint", str(checkpoint)))
    return overrides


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
