"""The RTFF behaviour tree (the method's hybrid policy, eq. 2), built without any hardware.

::

    RTFF (Parallel, success on all, unsynchronised)
    ├── Sense2BB (Sequence): ReadArms, EstimateFabric
    ├── Tasks (Selector without memory: every guard is re-checked every tick)
    │   ├── Safety (EternalGuard IsSafetyStopRequired) ─ StopAndLift
    │   ├── Done (with memory): IsFabricFlat ▸ HasConverged ▸ ReleaseAndGoHome
    │   │                        ▸ ConfirmPlacement
    │   ├── ServoPhase: IsEstimateFresh ▸ IsFabricFlat ▸ IsRoughlyAligned ▸ AreBothArmsGrasping
    │   │               ▸ ServoToTarget
    │   ├── HandoffPhase: IsEstimateFresh ▸ IsFabricFlat ▸ IsRoughlyAligned ▸ GraspForHandoff
    │   └── CoarsePhase: RunCoarsePolicy
    └── SendArmCommand

Re-wrinkling while servoing drops ``IsFabricFlat`` and the coarse phase takes over by
construction. Done needs a flat panel too: a wrinkled panel's centroid and least-squares yaw can
match the target's (‖ē‖ and θ within tolerance) while it is far from the flat target. Once its
guards pass, Done commits to the release (a sequence with memory; only Safety preempts it): the
pads only lift and leave, so nothing changes the panel any more, while the estimate does change
as the arms stop occluding it. Re-checking the guards let a learned estimate's frame-to-frame
jitter of a few millimetres bounce the tree from Done back into a new handoff dozens of times
in one episode. With the pads home, ``ConfirmPlacement`` (``TreeConfig.placement``, beyond
the method) checks the panel on an estimate that nothing hides: within the leave tolerances the
episode ends, otherwise Done fails and the phases below take the panel up again (a bounded
number of times).
In the
ablation "w/o VS" (``TreeConfig.visual_servo=False``) Tasks is Safety ▸ Done (HasTimeElapsed ▸
ReleaseAndGoHome) ▸ CoarsePhase. The action leaves only request
commands; ``SendArmCommand`` passes the tick's request through the dual-arm controller.
Hardware and models arrive through ``setup`` keyword arguments: ``arms``, ``camera``, ``clock``,
``estimates`` (the runtime's :class:`~perception.estimator.EstimateSource`), ``controller``,
``coarse_policy``, ``visual_servo``, ``template`` and optionally ``estop`` and
``hardware_fault``. The task's target reaches the tree through ``/task/target``, written by the
runtime.
"""

from __future__ import annotations

import py_trees
from py_trees.composites import Parallel, Selector, Sequence

from behaviors.actions.confirm_placement import ConfirmPlacement
from behaviors.actions.estimate_fabric import EstimateFabric
from behaviors.actions.grasp_for_handoff import GraspForHandoff
from behaviors.actions.read_arms import ReadArms
from behaviors.actions.release_and_go_home import ReleaseAndGoHome
from behaviors.actions.run_coarse_policy import RunCoarsePolicy
from behaviors.actions.send_arm_command import SendArmCommand
from behaviors.actions.servo_to_target import ServoToTarget
from behaviors.actions.stop_and_lift import StopAndLift
from behaviors.conditions.are_both_arms_grasping import AreBothArmsGrasping
from behaviors.conditions.has_converged import HasConverged
from behaviors.conditions.has_time_elapsed import HasTimeElapsed
from behaviors.conditions.is_estimate_fresh import IsEstimateFresh
from behaviors.conditions.is_fabric_flat import IsFabricFlat
from behaviors.conditions.is_roughly_aligned import IsRoughlyAligned
from behaviors.conditions.is_safety_stop_required import IsSafetyStopRequired
from behaviors.config import TreeConfig


def create_root(config: TreeConfig | None = None) -> py_trees.behaviour.Behaviour:
    """The root of the RTFF tree for ``config`` (the full method, or the w/o VS ablation)."""
    cfg = config or TreeConfig()
    th = cfg.thresholds
    sense = Sequence("Sense2BB", memory=False, children=[ReadArms(), EstimateFabric()])
    safety = py_trees.decorators.EternalGuard(
        name="Safety", child=StopAndLift(cfg.safety), condition=IsSafetyStopRequired(cfg.safety)
    )
    release = ReleaseAndGoHome(cfg.home, cfg.transfer)
    coarse_policy = RunCoarsePolicy(th.estimate_age_s.leave)
    coarse = Sequence("CoarsePhase", memory=False, children=[coarse_policy])
    if cfg.visual_servo:
        confirm = (
            [ConfirmPlacement(th.convergence, th.flatness, cfg.placement.max_retakes)]
            if cfg.placement.check
            else []
        )
        done = Sequence(
            "Done",
            memory=True,
            children=[
                IsFabricFlat(th.flatness, th.flatness_leave_estimates),
                HasConverged(th.convergence),
                release,
                *confirm,
            ],
        )
        servo = Sequence(
            "ServoPhase",
            memory=False,
            children=[
                IsEstimateFresh(th.estimate_age_s),
                IsFabricFlat(th.flatness, th.flatness_leave_estimates),
                IsRoughlyAligned(th.alignment_m),
                AreBothArmsGrasping(th.grasp_force_n),
                ServoToTarget(cfg.servo_max_occlusion),
            ],
        )
        handoff = Sequence(
            "HandoffPhase",
            memory=False,
            children=[
                IsEstimateFresh(th.estimate_age_s),
                IsFabricFlat(th.flatness, th.flatness_leave_estimates),
                IsRoughlyAligned(th.alignment_m),
                GraspForHandoff(cfg.grasp_points, cfg.transfer, cfg.handoff),
            ],
        )
        phases = [safety, done, servo, handoff, coarse]
    else:
        done = Sequence(
            "Done", memory=False, children=[HasTimeElapsed(cfg.coarse_only_duration_s), release]
        )
        phases = [safety, done, coarse]
    tasks = Selector("Tasks", memory=False, children=phases)
    return Parallel(
        "RTFF",
        policy=py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=False),
        children=[sense, tasks, SendArmCommand()],
    )
