"""Simulated arms: the :class:`~hardware.interfaces.Arm` and ``DualArm`` Protocols over the physics.

Each end-effector is a pad of :class:`~hardware.sim.physics.FabricTablePhysics`; the pad's
injected :class:`~hardware.interfaces.PadController` (the impedance law) runs inside the physics at
the low-level rate, so an arm only forwards commands and reports what a wrist F/T sensor and the
arm's kinematics would: the pad pose and the wrench on it. The arms never step the physics; the
simulated world does, on its clock. Ground truth (contacts, the true mesh) is on the physics, not
here.
"""

from __future__ import annotations

from hardware.interfaces import ArmCommand, ArmState, ConnectionContext, PairedDualArm
from hardware.sim.physics import FabricTablePhysics, side_index


class ArmNotConnectedError(RuntimeError):
    """An arm was used before :meth:`connect` or after :meth:`disconnect`."""


class SimArm(ConnectionContext):
    """One simulated end-effector; implements :class:`~hardware.interfaces.Arm`.

    Args:
        physics: the simulation whose pad this arm drives (built with pad controllers).
        side: ``"left"`` or ``"right"``.

    Raises:
        ValueError: an unknown side, or a physics without pads.
    """

    def __init__(self, physics: FabricTablePhysics, side: str) -> None:
        side_index(side)
        if not physics.has_pads:
            raise ValueError("SimArm needs a FabricTablePhysics built with pad_controllers")
        self.physics = physics
        self.side = side
        self._connected = False

    def connect(self) -> None:
        """Connect; idempotent."""
        self._connected = True

    def is_connected(self) -> bool:
        """Whether the arm is connected."""
        return self._connected

    def disconnect(self) -> None:
        """Lift the pad to hover height and stop it, then disconnect; idempotent."""
        if self._connected:
            self.physics.apply_to(self.side, ArmCommand())
        self._connected = False

    def read(self) -> ArmState:
        """The pad's pose and the wrench the environment exerts on it.

        Raises:
            ArmNotConnectedError: the arm is not connected.
        """
        self._require_connection("read")
        return self.physics.pad_states()[side_index(self.side)]

    def send(self, command: ArmCommand) -> None:
        """Command the pad until the next command.

        Raises:
            ArmNotConnectedError: the arm is not connected.
        """
        self._require_connection("send")
        self.physics.apply_to(self.side, command)

    def _require_connection(self, action: str) -> None:
        if not self._connected:
            raise ArmNotConnectedError(
                f"cannot {action}: the simulated {self.side} arm is not connected; call connect() "
                "or use it as a context manager"
            )


class SimDualArm(PairedDualArm):
    """Both simulated end-effectors; implements :class:`~hardware.interfaces.DualArm`.

    Args:
        physics: the simulation whose pads the arms drive.
    """

    def __init__(self, physics: FabricTablePhysics) -> None:
        super().__init__(SimArm(physics, "left"), SimArm(physics, "right"))
        self.physics = physics
