"""The coarse-policy interface: what the tree's ``RunCoarsePolicy`` leaf calls.

The coarse policy ``π^IL`` of the method flattens the fabric and brings it roughly onto the
target. Two implementations plug in here: the scripted expert (which also records
demonstrations) and the learned MACT policy. Both see the observation ``s_t = {M*, V̂, D_t,
E_t, m_t}`` and return the 8-D joint action ``a_t``; the tree passes that action through the
dual-arm controller, so a policy needs no knowledge of the safety limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import draccus
import numpy as np

from hardware.interfaces import DualArmCommand, DualArmState, RgbdFrame
from perception.estimator import FabricEstimate
from perception.template import TemplateMesh


@dataclass(frozen=True)
class CoarseObservation:
    """The observation ``s_t`` of the coarse policy.

    Attributes:
        target: (N, 3) target mesh ``M*`` in Σw, m.
        estimate: the latest fabric estimate (``V̂``, ``E_t``, ``ē``, ``Φ``, pose error).
        frame: the latest RGB-D frame (``D_t`` is its depth), or None before the first.
        arms: the state ``m_t`` of both arms.
        time: current time, s.
    """

    target: np.ndarray
    estimate: FabricEstimate
    frame: RgbdFrame | None
    arms: DualArmState
    time: float


@runtime_checkable
class CoarsePolicy(Protocol):
    """A policy for the coarse phase (flattening and coarse alignment)."""

    def reset(self) -> None:
        """Forget internal state (action chunks, scripted progress); called on phase entry."""

    def act(self, observation: CoarseObservation) -> DualArmCommand:
        """The joint action ``a_t = [a_L, a_R]`` for this control tick."""


@dataclass(frozen=True)
class CoarsePolicyContext:
    """What a coarse policy is built for.

    Attributes:
        template: the panel's template mesh.
        pad_radius_m: radius of the cell's pads seen from above, m (a policy that segments the
            camera's frames masks them out).
    """

    template: TemplateMesh
    pad_radius_m: float


@dataclass(frozen=True)
class CoarsePolicyConfig(draccus.ChoiceRegistry):
    """Base of the coarse-policy choices; ``type`` in the config names the registered kind."""

    def with_cell(
        self, control_period_s: float, workspace: tuple[float, float, float, float]
    ) -> CoarsePolicyConfig:
        """This config with the values that follow from the cell filled in (default: itself).

        Args:
            control_period_s: the tree's tick period, s.
            workspace: ``(x_min, x_max, y_min, y_max)`` where the pads may go, m.
        """
        return self

    def build(self, context: CoarsePolicyContext) -> CoarsePolicy:
        """The policy this config describes, for the context's panel and cell."""
        raise NotImplementedError(f"{type(self).__name__} does not implement build()")
