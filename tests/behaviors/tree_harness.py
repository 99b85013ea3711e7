"""A whole RTFF tree on fakes, ticked at 20 Hz of a settable clock.

The harness plays the runtime's part: it writes the task's target to the blackboard and runs
the scripted estimator behind :class:`app.runtime.SimTimeEstimates`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import py_trees
from behavior_fakes import (
    Clock,
    FakeArms,
    FakeCamera,
    PassThroughController,
    RecordingPolicy,
    ScriptedEstimator,
    dual_state,
)

from app.runtime import SimTimeEstimates
from behaviors import keys
from behaviors.config import ConvergenceConfig, GuardThresholds, TreeConfig
from behaviors.tree import create_root
from control.visual_servo import VisualServo
from perception.estimator import FabricEstimate
from perception.metrics import PlanarPoseError, place_mesh

PERIOD = 0.05
COARSE, HANDOFF, SERVO = "RunCoarsePolicy", "GraspForHandoff", "ServoToTarget"
RELEASE, CONFIRM, STOP = "ReleaseAndGoHome", "ConfirmPlacement", "StopAndLift"
HOME = ((-0.35, 0.0), (0.35, 0.0))


TICK_RATE_HZ = 1.0 / PERIOD


def scripted_config(flatness_leave_estimates: int = 1, **overrides) -> TreeConfig:
    """Default thresholds, K = 3, and Φ leaving on its first estimate below the threshold."""
    thresholds = GuardThresholds(
        convergence=ConvergenceConfig(hold_estimates=3),
        flatness_leave_estimates=flatness_leave_estimates,
    )
    values = dict(thresholds=thresholds)
    return TreeConfig(**{**values, **overrides})


class TreeHarness:
    """The tree of ``config`` on fakes; the estimator runs at ``estimator_rate_hz`` of tick time.

    By default the estimator runs at the tick rate, so every tick sees the script.
    """

    def __init__(
        self,
        template,
        config: TreeConfig | None = None,
        controller=None,
        estimator_rate_hz: float = TICK_RATE_HZ,
    ) -> None:
        self.template = template
        self.target = place_mesh(template.vertices, 0.02, 0.0, 0.05)
        self.clock = Clock()
        self.arms = FakeArms(self.clock)
        self.estimator = ScriptedEstimator()
        self.estimates = SimTimeEstimates(self.estimator, estimator_rate_hz)
        self.policy = RecordingPolicy()
        self.controller = controller or PassThroughController()
        self.estop = False
        self.hardware_fault: str | Exception = ""
        self.ticks = 0
        self.root = create_root(config or scripted_config())
        self.runtime = py_trees.blackboard.Client(name="test runtime")
        keys.register(self.runtime, writes=(keys.TARGET,))
        keys.write(self.runtime, keys.TARGET, self.target)  # what the runtime does
        self.tree = py_trees.trees.BehaviourTree(self.root)
        self.camera = FakeCamera(self.clock)
        self.tree.setup(
            arms=self.arms,
            camera=self.camera,
            clock=self.clock,
            estimates=self.estimates,
            controller=self.controller,
            coarse_policy=self.policy,
            visual_servo=VisualServo(),
            template=template,
            estop=lambda: self.estop,
            hardware_fault=self._hardware_fault,
        )
        self.tasks = next(node for node in self.root.iterate() if node.name == "Tasks")
        self.reader = py_trees.blackboard.Client(name="test reader")
        keys.register(self.reader, reads=keys.ALL_KEYS)
        self._base = FabricEstimate.from_vertices(template.vertices, self.target, 0.0)

    def _hardware_fault(self) -> str:
        if isinstance(self.hardware_fault, Exception):
            raise self.hardware_fault
        return self.hardware_fault

    def fabric(self, flatness: float, error: float, theta: float = 0.0) -> None:
        """Script the estimator's next estimates."""
        self.estimator.next = replace(
            self._base,
            flatness=flatness,
            mean_error=np.array([error, 0.0, 0.0]),
            pose_error=PlanarPoseError(error, 0.0, theta),
        )

    def pads(self, left_fz: float, right_fz: float, at_home: bool = False) -> None:
        xy = HOME if at_home else ((-0.1, 0.05), (0.1, -0.05))
        self.arms.state = dual_state(left_fz, right_fz, 0.0, *xy)

    def tick(self) -> str:
        """Tick once, advance the clock, and return the active leaf of Tasks."""
        self.tree.tick()
        self.ticks += 1
        self.clock.now = self.ticks * PERIOD
        return self.tasks.tip().name

    def read(self, key: keys.Key):
        return keys.read(self.reader, key)


def drive_to(h: TreeHarness, phase: str) -> None:
    """Script the fabric and pads of ``phase`` and tick until it is the active leaf."""
    setups = {
        COARSE: (0.5, 0.2, 0.0, 0.0),
        HANDOFF: (0.96, 0.03, 0.0, 0.0),
        SERVO: (0.96, 0.03, 3.0, 3.0),
        RELEASE: (0.99, 0.001, 3.0, 3.0),
    }
    flatness, error, left, right = setups[phase]
    h.fabric(flatness, error)
    h.pads(left, right)
    for _ in range(4):
        active = h.tick()
    assert active == phase
