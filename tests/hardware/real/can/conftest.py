"""An emulated CAN cell on python-can's virtual bus, driven without the tree."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from control.impedance import ImpedanceConfig, ImpedanceController
from hardware.cell import EpisodeStart
from hardware.interfaces import ArmCommand, DualArmCommand
from hardware.real.can.bus_faults import BusFaultConfig
from hardware.real.can.emulated_cell import EmulatedCanCell, EmulatedCanCellConfig

CONTROL_PERIOD_S = 0.05
PRESS = DualArmCommand(ArmCommand(fz=4.0), ArmCommand(fz=4.0))


def pad_laws() -> tuple[ImpedanceController, ImpedanceController]:
    """The default impedance law on both pads."""
    return ImpedanceController(ImpedanceConfig()), ImpedanceController(ImpedanceConfig())


CellFactory = Callable[..., EmulatedCanCell]


@pytest.fixture
def emulated_cell(template) -> Iterator[CellFactory]:
    """Builds and starts emulated cells (``bus_faults``, config keys); closes them afterwards.

    Garbage is collected and frozen first, as the assembly does for a real-time cell, so that no
    collection of the test session's objects stalls the link's threads.
    """
    cells: list[EmulatedCanCell] = []
    gc.collect()
    gc.freeze()

    def make(bus_faults: list[BusFaultConfig] = (), **config) -> EmulatedCanCell:
        cell_config = EmulatedCanCellConfig(bus_faults=list(bus_faults), **config)
        cell = cell_config.build(template, pad_laws(), 1.0 / CONTROL_PERIOD_S, seed=0)
        cells.append(cell)
        cell.start(EpisodeStart(seed=0))
        return cell

    yield make
    for cell in cells:
        cell.close()
    gc.unfreeze()


def drive(
    cell: EmulatedCanCell,
    duration_s: float,
    command: DualArmCommand = PRESS,
    until: Callable[[], bool] | None = None,
) -> None:
    """Send ``command`` each control period for ``duration_s`` of cell time, or ``until`` holds."""
    end = cell.now() + duration_s
    while cell.now() < end and not (until is not None and until()):
        if not cell.fault():
            cell.arms.send(command)
        time.sleep(CONTROL_PERIOD_S)


def ramp_profile(start: float, samples: int = 25) -> np.ndarray:
    """(samples, 3) twists whose v_x rises by 0.1 mm/s a sample from ``start``, m/s."""
    vx = start + 1e-4 * np.arange(samples)
    return np.column_stack([vx, np.zeros(samples), np.zeros(samples)])
