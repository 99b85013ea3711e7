"""Injected faults of the fabric-state estimator (``estimator.faults``).

The estimator is not the simulator's: it runs in perception on every cell, sim or real, and a
learned one can fail there as anywhere. So its faults are configured with the estimator, for
whichever kind is chosen, as a list of typed entries like the cell's sensor faults, each active
for a window of the time the estimator is asked at (:class:`~hardware.faults.FaultWindow`)::

    estimator:
      type: oracle
      faults:
        - {type: raise, start_s: 2.0, duration_s: 0.5}
        - {type: garbage, start_s: 6.0, duration_s: 0.2, values: nan}

* ``raise``: :meth:`~FaultyEstimator.estimate` raises :class:`InjectedEstimatorError`.
* ``garbage``: the estimate's mesh is replaced: ``nan`` makes it non-finite, ``random`` a finite
  mesh that is not the panel (vertices drawn uniformly in a 1 m × 1 m × 0.1 m box over the
  table, seeded by (seed, fault, time)), with everything derived from it measured again.

:class:`~perception.estimator.FaultyEstimator` injects them around any estimator; the estimator
choices build it when their ``faults`` list is not empty.
"""

from __future__ import annotations

from dataclasses import dataclass

import draccus
import numpy as np

from hardware.faults import FaultWindow

_GARBAGE_BOX_M = np.array([1.0, 1.0, 0.1])


class InjectedEstimatorError(RuntimeError):
    """The error a ``raise`` fault makes the estimator raise."""


@dataclass(frozen=True)
class EstimatorFaultConfig(FaultWindow, draccus.ChoiceRegistry):
    """Base of the estimator's faults; ``type`` names the registered kind."""


@EstimatorFaultConfig.register_subclass("raise")
@dataclass(frozen=True)
class EstimatorRaises(EstimatorFaultConfig):
    """The estimator raises :class:`InjectedEstimatorError` instead of estimating."""


@EstimatorFaultConfig.register_subclass("garbage")
@dataclass(frozen=True)
class EstimatorGarbage(EstimatorFaultConfig):
    """The estimator returns a garbage mesh.

    Attributes:
        values: ``nan`` (a non-finite mesh) or ``random`` (a finite mesh that is not the panel).
    """

    values: str = "nan"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.values not in ("nan", "random"):
            raise ValueError(f"values must be 'nan' or 'random', got {self.values!r}")

    def mesh(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """(count, 3) garbage vertices in Σw, m."""
        if self.values == "nan":
            return np.full((count, 3), np.nan)
        return (rng.random((count, 3)) - [0.5, 0.5, 0.0]) * _GARBAGE_BOX_M
