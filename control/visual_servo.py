"""Position-based visual servoing of a rigidly grasped panel (the method's fine-alignment law).

Error. :func:`perception.metrics.planar_pose_error` gives ``ē^p = (p, θ)``, the planar pose of
the predicted mesh ``V̂`` relative to the target ``V*`` about the target's centroid ``c*``:
``V̂ ≈ R(θ) (V* - c*) + c* + p``, so ``p = c - c*`` with ``c`` the centroid of ``V̂``.

Interaction matrix. While both pads press on the panel it moves rigidly with them. Let the panel's
planar twist be ``ξ = (v_c, ω)``, with ``v_c`` the velocity of its current centroid ``c``.
Rotating the panel by ``ω`` about ``c`` leaves ``c`` in place and rotates ``V̂`` about it, so the
error moves with the twist itself: ``ṗ = ċ = v_c`` and ``θ̇ = ω``, i.e. ``ė^p = ξ``. Pad ``i``
grasps the panel at ``g_i``; rigid motion gives it the planar twist

    v_i = v_c + ω J (g_i - c),    ω_i = ω,    J = [[0, -1], [1, 0]]  (ω × r in the plane),

so the dual-arm twist ``a = (v_L, ω_L, v_R, ω_R) ∈ R^6`` is ``a = G ξ`` with the 6x3 grasp
matrix ``G = [[I₂, J r_L], [0, 1], [I₂, J r_R], [0, 1]]``, ``r_i = g_i - c``. ``G`` has full
column rank (its ω rows alone fix ``ω``), so the error rate produced by a dual twist is the
least-squares rigid twist that explains it:

    ė^p = L a,    L = G⁺ = (Gᵀ G)⁻¹ Gᵀ   (3x6),    L G = I₃.

The law imposes ``ė^p = -λ ē^p``: ``a^vs = -λ L⁺ ē^p`` with the Moore–Penrose inverse
``L⁺ = (G⁺)⁺ = G``. Each pad therefore gets ``v_i = -λ (p + θ J r_i)`` and ``ω_i = -λ θ``: both
pads realise one rigid motion (equal yaw rates, pad velocities from the rigid twist), and on a
rigid panel the error decays exponentially, ``ē^p(t) = e^{-λt} ē^p(0)``.

Saturation scales the whole dual twist by one factor so that no pad exceeds the linear speed
limit and the yaw rate stays within the angular limit; scaling keeps the motion rigid and its
direction, so the error still decreases monotonically, only more slowly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hardware.interfaces import ArmCommand, DualArmCommand
from perception.metrics import PlanarPoseError, planar_pose_error

_J = np.array([[0.0, -1.0], [1.0, 0.0]])


@dataclass(frozen=True)
class VisualServoConfig:
    """Gains and saturations of the visual-servoing law.

    Attributes:
        gain: exponential decay rate ``λ`` of the pose error, 1/s.
        max_linear_speed: largest planar speed of either pad, m/s.
        max_angular_speed: largest yaw rate, rad/s.
        pressing_force: constant desired pressing force ``F_z^d`` of both pads, N.
    """

    gain: float = 1.5
    max_linear_speed: float = 0.05
    max_angular_speed: float = 0.3
    pressing_force: float = 4.0

    def __post_init__(self) -> None:
        for name in ("gain", "max_linear_speed", "max_angular_speed", "pressing_force"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")


@dataclass(frozen=True)
class VisualServoResult:
    """One evaluation of the law.

    Attributes:
        command: the dual-arm action ``a^vs`` with ``F_z^d`` on both arms (no profile).
        error: the planar pose error ``ē^p`` it was computed from.
        panel_twist: (3,) commanded rigid twist ``(v_cx, v_cy, ω)`` of the panel's centroid.
        saturation: factor in (0, 1] the unsaturated twist was scaled by.
    """

    command: DualArmCommand
    error: PlanarPoseError
    panel_twist: np.ndarray
    saturation: float


def grasp_matrix(grasps: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    """The 6x3 matrix ``G`` that maps a rigid panel twist to the two pads' planar twists.

    Args:
        grasps: (2, 2) xy positions of the left and right grasp points, metres.
        centroid: (2,) xy centroid of the current panel, metres.

    Returns:
        ``G`` with ``(v_L, ω_L, v_R, ω_R) = G (v_c, ω)``.
    """
    grasps = np.asarray(grasps, dtype=float).reshape(2, 2)
    offsets = grasps - np.asarray(centroid, dtype=float).reshape(2)
    matrix = np.zeros((6, 3))
    for arm, offset in enumerate(offsets):
        rows = slice(3 * arm, 3 * arm + 2)
        matrix[rows, :2] = np.eye(2)
        matrix[rows, 2] = _J @ offset
        matrix[3 * arm + 2, 2] = 1.0
    return matrix


def interaction_matrix(grasps: np.ndarray, centroid: np.ndarray) -> np.ndarray:
    """The 3x6 interaction matrix ``L = G⁺`` with ``ė^p = L (v_L, ω_L, v_R, ω_R)``.

    Args:
        grasps: (2, 2) xy positions of the left and right grasp points, metres.
        centroid: (2,) xy centroid of the current panel, metres.
    """
    return np.linalg.pinv(grasp_matrix(grasps, centroid))


class VisualServo:
    """The law ``a^vs = -λ L⁺ ē^p`` for two pads pressing on a rigidly moving panel.

    Args:
        config: gain, saturations and pressing force.
    """

    def __init__(self, config: VisualServoConfig | None = None) -> None:
        self.config = config or VisualServoConfig()

    def command(
        self, predicted: np.ndarray, target: np.ndarray, grasps: np.ndarray
    ) -> VisualServoResult:
        """Dual-arm twist that drives the predicted mesh onto the target.

        Args:
            predicted: (N, 3) predicted mesh ``V̂`` in Σw.
            target: (N, 3) target mesh ``V*`` with the same vertex order.
            grasps: (2, 2) or (2, 3) current left and right pad positions (only xy is used).

        Returns:
            The saturated command, the pose error and the panel twist.
        """
        cfg = self.config
        grasps = np.asarray(grasps, dtype=float)
        if grasps.shape not in ((2, 2), (2, 3)) or not np.all(np.isfinite(grasps)):
            raise ValueError(f"grasps must be finite (2, 2) or (2, 3), got shape {grasps.shape}")
        error = planar_pose_error(predicted, target)
        centroid = np.asarray(predicted, dtype=float)[:, :2].mean(axis=0)
        pseudo_inverse = grasp_matrix(grasps[:, :2], centroid)  # L⁺ = G, see the module docstring
        twists = -cfg.gain * pseudo_inverse @ error.as_vector()
        pad_speed = max(np.hypot(twists[0], twists[1]), np.hypot(twists[3], twists[4]))
        yaw_rate = abs(twists[2])
        saturation = min(
            1.0,
            cfg.max_linear_speed / pad_speed if pad_speed > 0 else 1.0,
            cfg.max_angular_speed / yaw_rate if yaw_rate > 0 else 1.0,
        )
        twists *= saturation
        left = ArmCommand(*twists[0:3], fz=cfg.pressing_force)
        right = ArmCommand(*twists[3:6], fz=cfg.pressing_force)
        panel_twist = -cfg.gain * saturation * error.as_vector()
        return VisualServoResult(DualArmCommand(left, right), error, panel_twist, saturation)
