"""Cost of one control tick of the RTFF tree: tree + controller, without the estimator.

Run: ``.venv/bin/python -m benchmarks.bench_tree`` (or through ``python -m benchmarks``).
Builds the real tree (:func:`behaviors.tree.create_root`) with the real
:class:`~control.controller.DualArmController` (safety-filter QP and Ruckig smoothers), the
visual-servoing law and the scripted expert, on arms, a camera and an estimator that return
fixed values instantly (the estimator behind :class:`app.runtime.SimTimeEstimates` at the run's
default rate, the target on the blackboard as the runtime writes it), and prints the median wall
time of ``tree.tick()`` in each phase. The issue's target is under 5 ms per tick.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import py_trees

from app.runtime import SimTimeEstimates
from behaviors import keys
from behaviors.config import TreeConfig
from behaviors.tree import create_root
from benchmarks.timing import median_ms
from control.controller import DualArmController
from control.impedance import ImpedanceController
from control.policies.expert import ScriptedExpert
from control.visual_servo import VisualServo
from hardware.interfaces import ArmState, CameraIntrinsics, DualArmState, RgbdFrame
from hardware.sim.world import SimWorld, SimWorldConfig
from perception.estimator import FabricEstimate
from perception.metrics import place_mesh
from perception.template import default_template

PERIOD_S = 0.05
ESTIMATOR_RATE_HZ = 10.0  # app.config.RunConfig's default
TARGET_MS = 5.0


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class _Arms:
    def __init__(self, clock: _Clock, pads_xy: np.ndarray, forces: tuple[float, float]) -> None:
        self.clock = clock
        self.states = [
            ArmState([*xy, 0.0 if f > 0 else 0.05], force=[0.0, 0.0, f])
            for xy, f in zip(pads_xy, forces, strict=True)
        ]

    def read(self) -> DualArmState:
        now = self.clock()
        return DualArmState(*(replace(state, timestamp=now) for state in self.states))

    def send(self, command) -> None:
        pass


class _Camera:
    def __init__(self, clock: _Clock) -> None:
        self.clock = clock
        intrinsics = CameraIntrinsics.from_fov(64, 48, 70.0, 55.0)
        self.frame = RgbdFrame(
            np.zeros((48, 64, 3), np.uint8), np.ones((48, 64), np.float32), intrinsics, np.eye(4)
        )

    def read(self) -> RgbdFrame:
        return replace(self.frame, timestamp=self.clock())


class _FixedEstimator:
    def __init__(self, estimate: FabricEstimate) -> None:
        self.estimate_value = estimate  # already measured against the task's target

    def reset(self) -> None:
        pass

    def estimate(self, frame, arms, time, target) -> FabricEstimate:
        return replace(self.estimate_value, timestamp=time)


def _wrinkled(template) -> np.ndarray:
    world = SimWorld(SimWorldConfig(), template, (ImpedanceController(), ImpedanceController()))
    return world.reset(seed=0).copy()


def _ticker(template, vertices, target, pads_xy, forces):
    py_trees.blackboard.Blackboard.clear()
    clock = _Clock()
    runtime = py_trees.blackboard.Client(name="bench runtime")
    keys.register(runtime, writes=(keys.TARGET,))
    keys.write(runtime, keys.TARGET, target)
    estimator = _FixedEstimator(FabricEstimate.from_vertices(vertices, target, 0.0))
    root = create_root(TreeConfig())
    tree = py_trees.trees.BehaviourTree(root)
    tree.setup(
        arms=_Arms(clock, pads_xy, forces),
        camera=_Camera(clock),
        clock=clock,
        estimates=SimTimeEstimates(estimator, ESTIMATOR_RATE_HZ),
        controller=DualArmController(),
        coarse_policy=ScriptedExpert(template),
        visual_servo=VisualServo(),
        template=template,
    )
    tasks = next(node for node in root.iterate() if node.name == "Tasks")

    def tick() -> None:
        tree.tick()
        clock.now += PERIOD_S

    tick()
    return tick, tasks


def _median_cpu_ms(tick, repeats: int) -> float:
    """Median process CPU time of one tick (less sensitive than wall time to a busy machine)."""
    times = []
    for _ in range(repeats):
        start = time.process_time()
        tick()
        times.append(time.process_time() - start)
    return 1000.0 * float(np.median(times))


def main() -> None:
    """Print the median tick cost per phase."""
    template = default_template()
    target = place_mesh(template.vertices, 0.05, -0.02, np.radians(20.0))
    near = place_mesh(template.vertices, 0.07, -0.01, np.radians(24.0))
    grasps = near[[int(np.argmin(near[:, 0])), int(np.argmax(near[:, 0]))], :2]
    scenarios = {
        "coarse (expert)": (_wrinkled(template), grasps, (0.0, 0.0), "RunCoarsePolicy"),
        "handoff": (near, grasps + 0.05, (0.0, 0.0), "GraspForHandoff"),
        "servo (VS)": (near, grasps, (3.0, 3.0), "ServoToTarget"),
    }
    worst = 0.0
    for name, (vertices, pads, forces, leaf) in scenarios.items():
        tick, tasks = _ticker(template, vertices, target, pads, forces)
        if tasks.tip().name != leaf:
            raise RuntimeError(f"{name}: expected {leaf} to be active, got {tasks.tip().name}")
        ms = median_ms(tick, repeats=201, warmup=20)
        cpu = _median_cpu_ms(tick, repeats=201)
        worst = max(worst, ms)
        print(f"tree tick, {name:<16} median {ms:6.2f} ms wall, {cpu:6.2f} ms CPU")
    verdict = "under" if worst < TARGET_MS else "OVER"
    print(f"slowest phase {worst:.2f} ms wall: {verdict} the {TARGET_MS:.0f} ms target")


if __name__ == "__main__":
    main()
