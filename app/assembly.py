"""The assembly of a cell: everything one run needs, built from a :class:`~app.config.RunConfig`.

:func:`assemble` resolves the plug-in choices of the config through their registries (the cell,
the estimator, the coarse policy), builds the panel's template, the task's targets, the dual-arm
controller, the visual-servoing law, the estimate source the runtime offers the tree and the tree
itself, and sets the tree up with them; the cell starts last, once all is built. It clears the
process-wide py_trees blackboard first, so a process assembles one run at a time.
"""

from __future__ import annotations

import gc
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import py_trees

from app.config import RunConfig
from app.plugins import load_plugins
from app.runtime import ThreadedEstimates, estimate_source
from app.task import TargetPose, check_targets, sample_target
from behaviors.tree import create_root
from control.controller import DualArmController
from control.impedance import ImpedanceController
from control.policies.base import CoarsePolicy, CoarsePolicyContext
from control.visual_servo import VisualServo
from hardware.cell import Cell, EpisodeStart
from perception.estimator import EstimateSource, EstimatorContext
from perception.template import TemplateMesh


@dataclass
class Assembly:
    """A run, built and set up, ready for the runtime loop.

    Attributes:
        config: the resolved config it was built from.
        template: the panel's template mesh.
        targets: the task's target poses, in order.
        target_meshes: (N, 3) flat target mesh of each pose.
        cell: the cell, started.
        estimates: the estimate source the tree reads.
        coarse: the coarse policy.
        controller: the dual-arm controller.
        tree: the set-up behaviour tree.
    """

    config: RunConfig
    template: TemplateMesh
    targets: list[TargetPose]
    target_meshes: list[np.ndarray]
    cell: Cell
    estimates: EstimateSource
    coarse: CoarsePolicy
    controller: DualArmController
    tree: py_trees.trees.BehaviourTree

    def close(self) -> None:
        """Stop the estimate source's thread (if it has one) and disconnect the cell."""
        close = getattr(self.estimates, "close", None)
        if close is not None:
            close()
        self.cell.close()
        if self.cell.realtime:
            gc.unfreeze()


def task_targets(config: RunConfig, template: TemplateMesh) -> list[TargetPose]:
    """The config's targets (each checked to fit the view), or one drawn from the task's seed.

    Raises:
        ValueError: a target puts the panel outside the camera's view of the table, or the panel
            fits nowhere in it.
    """
    task = config.task
    if not task.targets:
        return [sample_target(template, task.seed, config.view, task.target_margin_m)]
    targets = [TargetPose(t.x, t.y, t.yaw_deg) for t in task.targets]
    check_targets(template, targets, config.view, task.target_margin_m)
    return targets


def _warm_up(estimates: ThreadedEstimates, cell: Cell, target: np.ndarray) -> None:
    """Warm the threaded estimator up on the cell's first observation (if it can be read)."""
    try:
        frame, arms = cell.camera.read(), cell.arms.read()
    except Exception:  # the tree's Safety branch judges a device that fails
        return
    estimates.warm_up(frame, arms, cell.now(), target)


def estimator_error(error: ValueError, config: RunConfig) -> str:
    """What went wrong building the estimator, and for a checkpoint of another panel what to run.

    A checkpoint trained for one panel serves that panel (outline, piece, size and scale); the
    message names the shipped checkpoint that serves any panel and the commands that fine-tune
    one for the config's panel, or the oracle.
    """
    from app.config import SHIPPED_ANY_PANEL_CHECKPOINT
    from perception.gat import TemplateMismatchError  # torch: only on this error's path

    if not isinstance(error, TemplateMismatchError):
        return str(error)
    panel = config.panel
    flags = "".join(
        f" --{name} {value}"
        for name, value in (
            ("template", panel.template),
            ("piece", panel.piece),
            ("size", panel.size),
        )
        if value is not None
    )
    any_panel = (
        f"leave out --checkpoint for the shipped {SHIPPED_ANY_PANEL_CHECKPOINT.name}, which "
        "serves any panel, or "
        if SHIPPED_ANY_PANEL_CHECKPOINT.is_file() and error.path != SHIPPED_ANY_PANEL_CHECKPOINT
        else ""
    )
    if panel.scale != 1.0:
        return f"{error}: {any_panel}run --scale with --estimator oracle"
    shipped = SHIPPED_ANY_PANEL_CHECKPOINT
    init = f" --init {shipped}" if shipped.is_file() else ""
    return (
        f"{error}: {any_panel}fine-tune one for this panel (rtff generate-data{flags} --out "
        f"data/my_panel, then rtff train-gat --data data/my_panel --out runs/my_panel{init}) "
        "and run with --checkpoint runs/my_panel/best.safetensors, or run with --estimator oracle"
    )


def assemble(
    config: RunConfig, wrap_coarse: Callable[[CoarsePolicy], CoarsePolicy] | None = None
) -> Assembly:
    """Build and set up everything ``config`` describes (see the module).

    Args:
        config: the resolved config.
        wrap_coarse: turns the config's coarse policy into the one the tree calls (a recorder of
            demonstrations wraps it); None: the policy itself.

    Raises:
        ValueError: the config cannot be built (a target off the view, a bad checkpoint, an
            estimator that needs ground truth on a cell without it, ...).
    """
    load_plugins()
    py_trees.blackboard.Blackboard.clear()
    template = config.panel.load()
    targets = task_targets(config, template)
    seed = config.task.seed
    pad_laws = (ImpedanceController(config.impedance), ImpedanceController(config.impedance))
    cell = config.cell.build(template, pad_laws, config.control_rate_hz, seed)
    truth = None if cell.observer is None else cell.observer.vertices
    try:
        estimator = config.estimator.build(
            EstimatorContext(template, cell.pad_radius_m, seed=seed, truth=truth)
        )
    except ValueError as error:
        raise ValueError(estimator_error(error, config)) from None
    estimates = estimate_source(cell, estimator, config.estimator_rate_hz)
    coarse = config.coarse.build(CoarsePolicyContext(template, cell.pad_radius_m))
    if wrap_coarse is not None:
        coarse = wrap_coarse(coarse)
    controller = DualArmController(config.controller)
    tree = py_trees.trees.BehaviourTree(create_root(config.tree))
    tree.setup(
        arms=cell.arms,
        camera=cell.camera,
        clock=cell.now,
        hardware_fault=cell.fault,
        estimates=estimates,
        controller=controller,
        coarse_policy=coarse,
        visual_servo=VisualServo(config.visual_servo),
        template=template,
    )
    if cell.realtime:
        # a full collection over all that was just built (torch, numba, ...) holds the interpreter
        # for ~0.1 s, long enough to starve a live link's 500 Hz threads: collect before the
        # cell starts and keep what exists out of later collections
        gc.collect()
        gc.freeze()
    cell.start(EpisodeStart(seed=seed, neckline_deg=config.task.orientation_deg))
    target_meshes = [pose.mesh(template) for pose in targets]
    if isinstance(estimates, ThreadedEstimates):
        _warm_up(estimates, cell, target_meshes[0])
    return Assembly(
        config=config,
        template=template,
        targets=targets,
        target_meshes=target_meshes,
        cell=cell,
        estimates=estimates,
        coarse=coarse,
        controller=controller,
        tree=tree,
    )
