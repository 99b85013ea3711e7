"""The pad's low-level law as a compiled kernel: Cartesian impedance with force tracking in z.

An arm runs this law at its low-level rate, so it lives with the hardware: the simulator runs it
inside its compiled physics loop (no Python call per 2 ms tick), and
:class:`control.impedance.ImpedanceController`, which configures it and documents the law, calls
the same kernel, so both run one implementation. A gains array of ``GAINS`` floats holds the
law's parameters in the order of the ``G_*`` indices below.

The kernel is compiled without fast-math: it does the same floating-point operations in the same
order as plain Python would.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# Indices into a gains array.
G_STIFFNESS_XY = 0
G_DAMPING_XY = 1
G_PLANAR_FORCE_LIMIT = 2
G_STIFFNESS_YAW = 3
G_DAMPING_YAW = 4
G_TORQUE_LIMIT = 5
G_FORCE_LIMIT = 6
G_FORCE_GAIN = 7
G_APPROACH_SPEED = 8
G_CONTACT_DAMPING = 9
G_STIFFNESS_Z = 10
G_DAMPING_Z = 11
G_HOVER_HEIGHT = 12
GAINS = 13


@numba.njit(cache=True, fastmath=False)  # explicit: a fast-math caller must not lend its flags
def pad_wrench(gains, pose, twist, setpoint_pose, setpoint_twist, measured_fz, desired_fz, out):
    """Write the generalised force ``(F_x, F_y, F_z, τ_z)`` of the law to ``out`` (4,).

    Args:
        gains: (GAINS,) the law's parameters (``G_*`` indices).
        pose: (4,) pad pose ``(x, y, z, yaw)``.
        twist: (4,) pad twist.
        setpoint_pose: (4,) pose setpoint; its z is ignored.
        setpoint_twist: (4,) twist setpoint; its ż is ignored.
        measured_fz: vertical contact force at the wrist, N (positive while pressing).
        desired_fz: desired pressing force >= 0, N; 0 hovers at the gains' hover height.
        out: (4,) written with the wrench; ``F_z < 0`` pushes the pad down.
    """
    fx = gains[G_STIFFNESS_XY] * (setpoint_pose[0] - pose[0]) + gains[G_DAMPING_XY] * (
        setpoint_twist[0] - twist[0]
    )
    fy = gains[G_STIFFNESS_XY] * (setpoint_pose[1] - pose[1]) + gains[G_DAMPING_XY] * (
        setpoint_twist[1] - twist[1]
    )
    norm = math.hypot(fx, fy)
    limit = gains[G_PLANAR_FORCE_LIMIT]
    if norm > limit:
        fx *= limit / norm
        fy *= limit / norm
    angle = (setpoint_pose[3] - pose[3] + math.pi) % (2.0 * math.pi) - math.pi
    torque = gains[G_STIFFNESS_YAW] * angle + gains[G_DAMPING_YAW] * (setpoint_twist[3] - twist[3])
    force_limit = gains[G_FORCE_LIMIT]
    if desired_fz > 0:
        target = min(desired_fz, force_limit)
        reference_speed = -gains[G_APPROACH_SPEED] if measured_fz <= 0 else 0.0
        fz = -(target + gains[G_FORCE_GAIN] * (target - measured_fz)) - gains[G_CONTACT_DAMPING] * (
            twist[2] - reference_speed
        )
    else:
        hover = gains[G_STIFFNESS_Z] * (gains[G_HOVER_HEIGHT] - pose[2])
        fz = hover - gains[G_DAMPING_Z] * twist[2]
    torque_limit = gains[G_TORQUE_LIMIT]
    out[0] = fx
    out[1] = fy
    out[2] = min(max(fz, -force_limit), force_limit)
    out[3] = min(max(torque, -torque_limit), torque_limit)


def check_gains(gains: np.ndarray) -> np.ndarray:
    """``gains`` as a float array of ``GAINS`` finite values.

    Raises:
        ValueError: on the wrong shape or non-finite values.
    """
    array = np.ascontiguousarray(gains, dtype=np.float64)
    if array.shape != (GAINS,) or not np.all(np.isfinite(array)):
        raise ValueError(f"pad law gains must be {GAINS} finite floats, got shape {array.shape}")
    return array
