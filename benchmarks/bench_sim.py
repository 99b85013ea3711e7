"""Speed of the simulated fabric table: physics real-time factor and RGB-D frame time.

Run: ``.venv/bin/python -m benchmarks.bench_sim`` (or through ``python -m benchmarks``).
Prints medians over several repeats of

* the real-time factor (simulated seconds per second) of the default configuration with both pads
  pressing with 4 N and dragging (translating and turning), on one core (every kernel is
  single-threaded): wall clock, and process CPU time (less sensitive to other jobs on a shared
  machine); target: >= 20x;
* the same for the cloth alone (no pads, as in initial-state generation);
* the time of one RGB-D frame of the default world (render of table, fabric, pads and arm links
  plus the sensor noise model); target: <= 5 ms.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from control.impedance import ImpedanceController
from hardware.interfaces import ArmCommand, DualArmCommand
from hardware.sim.materials import MATERIAL_PRESETS
from hardware.sim.physics import FabricTablePhysics, PhysicsConfig
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.template import default_template

REPEATS = 5
SIM_SECONDS = 2.0
FRAMES = 21
DRAG = (
    ArmCommand(vx=0.04, vy=0.02, wz=0.2, fz=4.0),
    ArmCommand(vx=-0.03, vy=-0.03, wz=-0.2, fz=4.0),
)


def _timed(physics: FabricTablePhysics) -> tuple[float, float]:
    """Real-time factors (wall, CPU) of ``physics.step(SIM_SECONDS)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    physics.step(SIM_SECONDS)
    return (
        SIM_SECONDS / (time.perf_counter() - wall),
        SIM_SECONDS / max(time.process_time() - cpu, 1e-9),
    )


def _pressing_and_dragging(config: PhysicsConfig) -> list[tuple[float, float]]:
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
        physics.step(1.0)  # descend and press
        sign = 1.0 if repeat % 2 == 0 else -1.0  # drag towards and away from each other
        left, right = DRAG
        physics.apply(
            ArmCommand(sign * left.vx, left.vy, left.wz, left.fz),
            ArmCommand(sign * right.vx, right.vy, right.wz, right.fz),
        )
        factors.append(_timed(physics))
    return factors


def _cloth_only(config: PhysicsConfig) -> list[tuple[float, float]]:
    template = default_template()
    physics = FabricTablePhysics(template, MATERIAL_PRESETS["default"], config)
    physics.step(0.05)
    factors = []
    for _ in range(REPEATS):
        physics.reset(template.vertices + np.array([0.0, 0.0, 0.05]))  # falls onto the table
        factors.append(_timed(physics))
    return factors


def _frame_ms() -> tuple[float, float]:
    """Median (wall, CPU) time of one fresh RGB-D frame (``camera.read()`` after a step), ms."""
    template = default_template()
    world = SimWorld(SimWorldConfig(), template, (ImpedanceController(), ImpedanceController()))
    world.reset(template.vertices, pad_positions=np.array([[-0.12, 0.0], [0.12, 0.05]]))
    world.arms.connect()
    world.camera.connect()
    command = DualArmCommand(*DRAG)
    wall, cpu = [], []
    for k in range(FRAMES + 2):
        world.arms.send(command)
        world.step()  # a new scene revision: the next read renders again
        start, start_cpu = time.perf_counter(), time.process_time()
        world.camera.read()
        if k >= 2:  # the first two include JIT compilation
            wall.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
    return 1000.0 * statistics.median(wall), 1000.0 * statistics.median(cpu)


def _report(label: str, factors: list[tuple[float, float]]) -> None:
    wall = statistics.median(f[0] for f in factors)
    cpu = statistics.median(f[1] for f in factors)
    print(f"  {label}: median real-time factor {wall:.1f}x wall, {cpu:.1f}x CPU time")


def main() -> None:
    config = PhysicsConfig()
    print(
        f"bench_sim: {default_template().n_vertices} vertices, "
        f"{config.low_level_rate_hz:.0f} Hz ticks, "
        f"{config.substeps_per_tick} substep(s) x {config.iterations} iterations, "
        f"{config.limit_sweeps} strain-limit sweeps at most, one core"
    )
    _report("both pads pressing 4 N and dragging (target >= 20x)", _pressing_and_dragging(config))
    _report("cloth only, falling onto the table", _cloth_only(config))
    wall, cpu = _frame_ms()
    print(
        f"  RGB-D frame (640 x 480, render + noise, target <= 5 ms): median {wall:.2f} ms wall, "
        f"{cpu:.2f} ms CPU time"
    )


if __name__ == "__main__":
    main()
