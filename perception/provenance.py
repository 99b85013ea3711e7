"""Which code made an artefact: the installed rtff version and, in a git checkout, its commit."""

from __future__ import annotations

import os
import platform
import shlex
import subprocess
import sys
from functools import lru_cache
from importlib import metadata
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]


@lru_cache(maxsize=1)
def code_version() -> dict:
    """``{"version", "commit", "dirty"}`` of the running code.

    ``commit`` is the checkout's HEAD and ``dirty`` whether tracked files differ from it; both
    are None outside a git checkout (or without git).
    """
    try:
        version = metadata.version("rtff")
    except metadata.PackageNotFoundError:
        version = None
    commit = dirty = None
    try:
        commit = _git("rev-parse", "HEAD")
        dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.CalledProcessError):
        commit = dirty = None
    return {"version": version, "commit": commit, "dirty": dirty}


def made_by() -> dict:
    """What made a result: :func:`code_version`, the command line, Python and the machine."""
    return {
        **code_version(),
        "command": shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "python": platform.python_version(),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, "
        f"{platform.system()} {platform.release()}",
    }


def describe(version: dict | None) -> str:
    """One line for a model card: ``commit abc1234 (uncommitted changes)``, or what is known."""
    if not version or not version.get("commit"):
        return "not recorded"
    text = f"commit {version['commit'][:12]}"
    return text + (" (with uncommitted changes)" if version.get("dirty") else "")


def _git(*args: str) -> str:
    done = subprocess.run(
        ["git", *args], cwd=_ROOT, capture_output=True, text=True, check=True, timeout=10
    )
    return done.stdout.strip()
