"""Per-tick cost of the control chain: safety filter (casadi QP) + both Ruckig smoothers.

Run with ``python -m benchmarks.bench_control`` (or through ``python -m benchmarks``).
"""

from __future__ import annotations

import time

import numpy as np

from control.controller import DualArmController
from control.visual_servo import VisualServo
from hardware.interfaces import ArmCommand, ArmState, DualArmCommand, DualArmState
from perception.metrics import place_mesh
from perception.template import default_template

TICKS = 2000
SEED = 0


def _random_ticks(controller, rng):
    """Random requests (half of them beyond the limits) from pads wandering in the workspace."""
    limits = controller.config.safety.speed_limits
    pads = np.array([[-0.2, 0.0], [0.2, 0.05]])
    dt = controller.config.safety.control_period
    step_ms, solve_ms = [], []
    for tick in range(TICKS):
        values = rng.uniform(-2.0, 2.0, 6) * limits
        requested = DualArmCommand(ArmCommand(*values[:3], fz=4.0), ArmCommand(*values[3:], fz=4.0))
        grasp = 4.0 if (tick // 200) % 2 else 0.0
        state = DualArmState(
            ArmState([*pads[0], 0.0], force=[0, 0, grasp]),
            ArmState([*pads[1], 0.0], force=[0, 0, grasp]),
        )
        started = time.perf_counter()
        step = controller.step(requested, state)
        step_ms.append((time.perf_counter() - started) * 1e3)
        solve_ms.append(step.safety.solve_time_s * 1e3)
        pads = pads + dt * step.command.as_vector().reshape(2, 4)[:, :2]
    return np.array(step_ms), np.array(solve_ms)


def _visual_servo_ms(rng, repeats=500):
    template = default_template()
    target = place_mesh(template.vertices, 0.0, 0.0, 0.0)
    current = place_mesh(template.vertices, 0.02, -0.01, 0.2)
    servo = VisualServo()
    times = []
    for _ in range(repeats):
        grasps = current[rng.choice(template.n_vertices, 2, replace=False), :2]
        started = time.perf_counter()
        servo.command(current, target, grasps)
        times.append((time.perf_counter() - started) * 1e3)
    return float(np.median(times))


def main() -> None:
    """Print the median per-tick costs of the control layer."""
    rng = np.random.default_rng(SEED)
    controller = DualArmController()
    _random_ticks(controller, rng)  # warm-up
    controller.reset()
    step_ms, solve_ms = _random_ticks(controller, rng)
    print(f"control: {TICKS} ticks, random requests, solver {controller.config.safety.solver}")
    print(
        f"  filter + both smoothers per tick: median {np.median(step_ms):.3f} ms, "
        f"p99 {np.percentile(step_ms, 99):.3f} ms (target < 2 ms)"
    )
    print(f"  safety filter QP solve:          median {np.median(solve_ms):.3f} ms")
    print(f"  visual-servoing law (562 verts): median {_visual_servo_ms(rng):.3f} ms")


if __name__ == "__main__":
    main()
