"""Run every benchmark: ``python -m benchmarks [NAME ...]`` (``make bench``).

Each ``benchmarks/bench_<name>.py`` has a ``main()`` that prints its own medians.
"""

import importlib
import pkgutil
import platform
import sys
from pathlib import Path

import benchmarks


def run(names: list[str]) -> None:
    """Run the named benchmarks (all of them when ``names`` is empty)."""
    found = sorted(
        m.name
        for m in pkgutil.iter_modules([str(Path(benchmarks.__file__).parent)])
        if m.name.startswith("bench_")
    )
    chosen = [n for n in found if not names or n.removeprefix("bench_") in names or n in names]
    machine = platform.processor() or platform.machine()
    print(f"# rtff benchmarks on {platform.node()} ({machine}, Python {platform.python_version()})")
    for name in chosen:
        print(f"\n## {name}")
        importlib.import_module(f"benchmarks.{name}").main()


if __name__ == "__main__":
    run(sys.argv[1:])
