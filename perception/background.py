"""A worker thread that runs one call beside the caller's own work, and survives ``fork``.

The perception stages overlap a few independent steps of about a millisecond or more (the table
plane beside the colour clustering, half of a neighbour search beside the other half) on the
second core. The call must release the GIL (numpy, OpenCV and ``nogil`` numba kernels do) to run
in parallel. A process forked from one that used the thread gets a new one: a thread pool's
threads do not exist in a forked child, and work submitted to them would never run. A pickled
copy (an object sent to a spawned worker) starts its own thread too.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")


class BackgroundThread:
    """One lazily started worker thread, started anew in a forked process.

    Args:
        name: prefix of the thread's name (shown by debuggers and profilers).
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self._pool: ThreadPoolExecutor | None = None
        self._pid: int | None = None

    def __getstate__(self) -> dict:
        """Pickled without the thread (a copy in another process starts its own)."""
        return {"name": self.name, "_pool": None, "_pid": None}

    def submit(self, function: Callable[..., T], *args: object) -> Future[T]:
        """Start ``function(*args)`` on the worker thread; its future holds the result."""
        if self._pool is None or self._pid != os.getpid():
            self._pool = ThreadPoolExecutor(1, thread_name_prefix=self.name)
            self._pid = os.getpid()
        return self._pool.submit(function, *args)
