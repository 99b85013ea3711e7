"""A kinematic stand-in for two pressing pads, for testing scripted motion without physics."""

import numpy as np

from hardware.interfaces import ArmState, DualArmCommand, DualArmState

HOVER = 0.05


class KinematicArms:
    """Pads follow commanded velocities exactly; pressing puts them on the table with F_z = F_z^d.

    Records, per tick, whether each pad moved in the plane while touching the table but not yet
    pressing with its full force (dragging while descending), so tests can forbid it.
    """

    def __init__(self, left_xy, right_xy):
        self.xy = np.array([left_xy, right_xy], dtype=float)
        self.z = np.full(2, HOVER)
        self.force = np.zeros(2)
        self.yaw = np.zeros(2)
        self.time = 0.0
        self.log = []

    def state(self) -> DualArmState:
        arms = [
            ArmState(
                [*self.xy[i], self.z[i]],
                [0, 0, self.yaw[i]],
                [0, 0, self.force[i]],
                timestamp=self.time,
            )
            for i in range(2)
        ]
        return DualArmState(*arms)

    def apply(self, command: DualArmCommand, dt: float) -> None:
        for i, arm in enumerate((command.left, command.right)):
            velocity = np.array([arm.vx, arm.vy])
            touching = self.z[i] < 0.5 * HOVER
            self.log.append((self.time, i, np.linalg.norm(velocity) > 1e-9, touching, arm.fz))
            self.xy[i] += velocity * dt
            self.yaw[i] += arm.wz * dt
            if arm.fz > 0:
                # descends within two ticks, then presses with the requested force
                self.z[i] = max(0.0, self.z[i] - 0.03)
                self.force[i] = arm.fz if self.z[i] == 0.0 else 0.0
            else:
                self.z[i] = min(HOVER, self.z[i] + 0.03)
                self.force[i] = 0.0
        self.time += dt
