"""Discovery of the plug-ins: every module named in the ``rtff.plugins`` entry-point group.

A plug-in module registers its kinds when it is imported (``@CellConfig.register_subclass``,
``@EstimatorConfig.register_subclass``, ``@CoarsePolicyConfig.register_subclass``). rtff's own
kinds are declared in its ``pyproject.toml`` the same way a third-party package declares its
own::

    [project.entry-points."rtff.plugins"]
    my_cell = "my_package.my_cell"
"""

from __future__ import annotations

import functools
import importlib
from importlib.metadata import entry_points

GROUP = "rtff.plugins"


class PluginError(ImportError):
    """A declared plug-in module that cannot be imported."""


@functools.cache
def load_plugins() -> tuple[str, ...]:
    """Import every plug-in module once; the names of the modules, sorted.

    Raises:
        PluginError: a declared module fails to import (names the entry point and the cause).
    """
    loaded = []
    for point in sorted(entry_points(group=GROUP), key=lambda p: p.name):
        try:
            importlib.import_module(point.value)
        except Exception as error:
            raise PluginError(
                f"plug-in {point.name!r} ({point.value}) cannot be imported: {error}"
            ) from error
        loaded.append(point.value)
    return tuple(loaded)
