"""Timing helpers shared by the benchmarks."""

import time
from collections.abc import Callable

import numpy as np


def median_ms(function: Callable[[], object], repeats: int = 21, warmup: int = 2) -> float:
    """Median wall time of ``function()`` in milliseconds over ``repeats`` calls."""
    for _ in range(warmup):
        function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return 1000.0 * float(np.median(times))
