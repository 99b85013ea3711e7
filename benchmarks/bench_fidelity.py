"""Fidelity of the simulated fabric table: how much the fabric stretches, drags, slips and buckles.

Run: ``.venv/bin/python -m benchmarks fidelity`` (or ``python -m benchmarks.bench_fidelity``).
Runs the scenarios of :mod:`hardware.sim.scenarios` on the default material and template

* rest: the flat panel left alone for 2 s (drift, strain);
* one pad dragging at 4 N, and at 1.0 / 0.5 / 0.3 / 0.2 N around the slip threshold
  (``F* = 0.39 N``, ``F_k = 0.26 N`` here): follow ratio of the fabric under the pad, of the
  panel's centroid, drag force, strain;
* two-pad compression and lift: ridge height while pressed and 2 s after the lift, strain;
* two pads pulled apart on the flat panel (6 cm either side of its centre, each commanded 5.5 cm
  outwards):
  the fabric between them is taut from the start, so the pads must slide over it; how far any
  vertex moved, strain;
* the ridge experiments behind ``YARN_BENDING_FACTOR`` (8 seeds each on ``default``,
  ``polyester_medium`` and ``cotton_heavy``): how often the ridge stands after the lift (at
  least 0.7 of its pressed height) and how often pulling apart across it flattens the strip
  between the pads (to at most 0.35 of its height, flatness at least 0.9 and 0.15 above
  before), rtff only;
* in-plane shear: the strips within 5 cm of the panel's left and right edges are pinned and the
  right one moved along y, shearing the panel by 0.7–5.6 %; a simple shear γ stretches an edge
  at 60° by about 0.43 γ, so edges stretched beyond that show the membrane resisting the shear,
  which a textile does not this far (rtff only: pins are a privileged hook of its simulator);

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

import numpy as np

from control.impedance import ImpedanceController
from hardware.sim import scenarios
from hardware.sim.materials import MATERIAL_PRESETS
from hardware.sim.physics import FabricTablePhysics, PhysicsConfig
from perception.metrics import flatness
from perception.template import default_template

DRAG_FORCES_N = (4.0, 1.0, 0.5, 0.3, 0.2)
RIDGE_MATERIALS = ("default", "polyester_medium", "cotton_heavy")
RIDGE_SEEDS = range(8)
SHEAR_SHIFTS_M = (0.0025, 0.005, 0.01, 0.02)
FLAT_PULL_PADS = np.array([[-0.06, 0.0], [0.06, 0.0]])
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
    taut = scenarios.pull_apart(table, template, template.vertices, FLAT_PULL_PADS)
    moved = float(np.abs(taut.end[:, :2] - template.vertices[:, :2]).max())
    print(
        f"  pulled apart on the flat panel: no vertex moved more than {moved * 1000:.1f} mm; "
        f"strain {_strain(taut.strain)}"
    )
    print(f"  ({time.process_time() - start:.1f} s CPU time)")


def ridge_rates(config: PhysicsConfig) -> None:
    """Print how often a ridge stands after the lift and pulling apart flattens it."""
    template = default_template()
    start = time.process_time()
    for name in RIDGE_MATERIALS:
        stood = flattened = 0
        for seed in RIDGE_SEEDS:
            physics = FabricTablePhysics(
                template,
                MATERIAL_PRESETS[name],
                config,
                pad_controllers=(ImpedanceController(), ImpedanceController()),
                seed=seed,
            )
            buckle = scenarios.compression(physics, template)
            stood += buckle.survival >= 0.7
            pull = scenarios.pull_apart(physics, template, buckle.lifted, buckle.lifted_pads)
            flattened += (
                pull.band_before_m >= 0.02
                and pull.band_after_m <= 0.35 * pull.band_before_m
                and flatness(pull.end) >= max(0.9, flatness(buckle.lifted) + 0.15)
            )
        n = len(RIDGE_SEEDS)
        print(f"  ridge on {name}: stands {stood}/{n}, pulling apart flattens it {flattened}/{n}")
    print(f"  ({time.process_time() - start:.1f} s CPU time)")


def shear(config: PhysicsConfig) -> None:
    """Print the edges' strain when pinned strips shear the panel in its plane."""
    template = default_template()
    rest = template.vertices
    physics = FabricTablePhysics(template, MATERIAL_PRESETS["default"], config)
    left = np.flatnonzero(rest[:, 0] < rest[:, 0].min() + 0.05)
    right = np.flatnonzero(rest[:, 0] > rest[:, 0].max() - 0.05)
    pinned = np.concatenate([left, right])
    width = rest[right, 0].mean() - rest[left, 0].mean()
    for shift in SHEAR_SHIFTS_M:
        physics.reset(rest)
        steps = 50
        for k in range(1, steps + 1):  # over 1 s, then held for 0.5 s
            targets = physics.vertices[pinned]
            targets[len(left) :, 1] = rest[right, 1] + shift * k / steps
            physics.pin(pinned, targets)
            physics.step(1.0 / steps)
        physics.pin(pinned)
        physics.step(0.5)
        strain = scenarios.edge_strains(physics.vertices, template)
        print(
            f"  shear {100 * shift / width:.1f} %: stretch max {_pct(strain.max())}, "
            f"shortening max {_pct(-strain.min())}, "
            f"highest vertex {physics.vertices[:, 2].max() * 1000:.1f} mm"
        )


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
        label = (
            f"{name}: {config.substeps_per_tick} substep(s) x {config.iterations} iterations, "
            f"strain limit {_pct(config.strain_limit)} ({config.limit_sweeps} sweeps at most), "
            f"compression stiffness x {config.compression_ratio}"
        )
        report(label, rtff_table(config))
        ridge_rates(config)
        shear(config)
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
