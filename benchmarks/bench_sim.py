"""Real-time factor of the fabric-table physics: both pads pressing and dragging.

Run: ``.venv/bin/python -m benchmarks.bench_sim`` (or through ``python -m benchmarks``).
Prints the median real-time factor (simulated seconds per wall-clock second, one core) of the
default configuration over several repeats, plus the no-pad (initial-state generation) case.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from control.impedance import ImpedanceController
from hardware.interfaces import ArmCommand
from hardware.sim.materials import MATERIAL_PRESETS
from hardware.sim.physics import FabricTablePhysics, PhysicsConfig
from perception.template import default_template

REPEATS = 5
SIM_SECONDS = 2.0


def _pressing_and_dragging_rtf(config: PhysicsConfig) -> list[float]:
    template = default_template()
    physics = FabricTablePhysics(
        template,
        MATERIAL_PRESETS["default"],
        config,
        pad_controllers=(ImpedanceController(), ImpedanceController()),
    )
    physics.step(0.05)  # JIT warm-up
    factors = []
    for repeat in range(REPEATS):
        physics.reset(template.vertices, pad_positions=np.array([[-0.12, 0.0], [0.12, 0.05]]))
        physics.apply(ArmCommand(fz=4.0), ArmCommand(fz=4.0))
        physics.step(0.3)
        direction = 1.0 if repeat % 2 == 0 else -1.0
        physics.apply(
            ArmCommand(vx=0.04 * direction, vy=0.02, wz=0.2, fz=4.0),
            ArmCommand(vx=0.03 * direction, vy=-0.03, wz=-0.2, fz=4.0),
        )
        start = time.perf_counter()
        physics.step(SIM_SECONDS)
        factors.append(SIM_SECONDS / (time.perf_counter() - start))
    return factors


def _free_cloth_rtf(config: PhysicsConfig) -> list[float]:
    template = default_template()
    physics = FabricTablePhysics(template, MATERIAL_PRESETS["default"], config)
    physics.step(0.05)
    factors = []
    for _ in range(REPEATS):
        lifted = template.vertices + np.array([0.0, 0.0, 0.05])
        physics.reset(lifted)
        start = time.perf_counter()
        physics.step(SIM_SECONDS)
        factors.append(SIM_SECONDS / (time.perf_counter() - start))
    return factors


def main() -> None:
    config = PhysicsConfig()
    pads = _pressing_and_dragging_rtf(config)
    free = _free_cloth_rtf(config)
    print(
        f"bench_sim: {default_template().n_vertices} vertices, "
        f"{config.low_level_rate_hz:.0f} Hz ticks, "
        f"{config.substeps_per_tick} substeps x {config.iterations} iterations"
    )
    print(
        f"  both pads pressing and dragging: median real-time factor {statistics.median(pads):.1f}x"
    )
    print(
        "  cloth only (falling onto the table): "
        f"median real-time factor {statistics.median(free):.1f}x"
    )


if __name__ == "__main__":
    main()
