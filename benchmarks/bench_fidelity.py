"""Fidelity of the simulated fabric table: how much the fabric stretches, drags, slips and buckles.

Run: ``.venv/bin/python -m benchmarks fidelity`` (or ``python -m benchmarks.bench_fidelity``).
Runs the scenarios of :mod:`hardware.sim.scenarios` on the default material and template

* rest: the flat panel left alone for 2 s (drift, strain);
* one pad dragging at 4 N, and at 1.0 / 0.5 / 0.3 / 0.2 N around the slip threshold
  (``F* = 0.39 N``, ``F_k = 0.26 N`` here): follow ratio of the fabric under the pad, of the
  panel's centroid, drag force, strain;
* two-pad compression and lift: ridge height while pressed and 2 s after the lift, strain;

for rtff's simulator in its default configuration and for MuJoCo on the same mesh when the
``mujoco`` package is installed (``benchmarks/mujoco_table.py``; see its caveats). Strain is
``L / L_0 - 1`` per template edge, sampled every 10 ms: p99 is the worst instant's 99th
percentile over edges, max the largest stretch seen, shortening the largest compression (edges
crossing a fold tighter than the mesh can bend must shorten, so it is reported, not bounded).
The simulator's speed is ``bench_sim``'s.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable

from control.impedance import ImpedanceController
from hardware.sim import scenarios
from hardware.sim.materials import MATERIAL_PRESETS
from hardware.sim.physics import FabricTablePhysics, PhysicsConfig
from perception.template import default_template

DRAG_FORCES_N = (4.0, 1.0, 0.5, 0.3, 0.2)
CONFIGS = {"rtff": PhysicsConfig()}


def _pct(value: float) -> str:
    return f"{100.0 * value:.2f} %"


def _strain(stats: scenarios.StrainStats) -> str:
    return f"p99 {_pct(stats.p99)}, max {_pct(stats.max)}, shortening {_pct(stats.max_compression)}"


def report(name: str, make_table: Callable[[], scenarios.FabricTable]) -> None:
    """Run every scenario on a fresh table from ``make_table`` and print the results."""
    template = default_template()
    table = make_table()
    start = time.process_time()
    print(f"\n### {name}")
    result = scenarios.rest(table, template)
    print(f"  rest 2 s: drift {result.drift_m * 1000:.3f} mm; strain {_strain(result.strain)}")
    for fz in DRAG_FORCES_N:
        drag = scenarios.drag(table, template, fz)
        print(
            f"  drag at {fz:.1f} N: follow {drag.follow_ratio:.2f}, panel {drag.panel_ratio:.2f}, "
            f"drag force {drag.drag_force_n:.2f} N; strain {_strain(drag.strain)}"
        )
    buckle = scenarios.compression(table, template)
    print(
        f"  compression: ridge {buckle.ridge_height_m * 1000:.1f} mm pressed, "
        f"{buckle.lifted_height_m * 1000:.1f} mm 2 s after the lift "
        f"(survival {buckle.survival:.2f}); strain {_strain(buckle.strain)}"
    )
    print(f"  ({time.process_time() - start:.1f} s CPU time)")


def main() -> None:
    template = default_template()
    material = MATERIAL_PRESETS["default"]

    def rtff_table(config: PhysicsConfig) -> Callable[[], FabricTablePhysics]:
        return lambda: FabricTablePhysics(
            template,
            material,
            config,
            pad_controllers=(ImpedanceController(), ImpedanceController()),
        )

    for name, config in CONFIGS.items():
        label = f"{name}: {config.substeps_per_tick} substep(s) x {config.iterations} iterations"
        report(label, rtff_table(config))
    if importlib.util.find_spec("mujoco") is None:
        print("\n### MuJoCo: not installed (pip install -e '.[mujoco]' to cross-check)")
        return
    from benchmarks.mujoco_table import MujocoFabricTable

    report(
        "MuJoCo",
        lambda: MujocoFabricTable(
            template, material, pad_controllers=(ImpedanceController(), ImpedanceController())
        ),
    )


if __name__ == "__main__":
    main()
