"""Every blackboard key of the RTFF tree, declared once with its type and meaning.

Leaves never spell a key themselves: they pass :class:`Key` objects to :func:`attach`, which
registers exactly the read and write access the leaf declares, and read them with :func:`read`.
Writers are the ``Sense2BB`` leaves (the tick's time and index and the sensor data, once per
tick), the action leaves (their command request and the active phase) and the ``Safety`` check
(the latched fault).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import py_trees


@dataclass(frozen=True)
class Key:
    """One blackboard key.

    Attributes:
        name: absolute blackboard name.
        type: the Python type of its value (documentation; ``None`` values mean "not yet").
        meaning: what the value is, with units.
    """

    name: str
    type: str
    meaning: str


TIME = Key("/time/now", "float", "time of the current tick, s (sim time in simulation)")
TICK = Key(
    "/time/tick",
    "int",
    "index of the current tick within the current target: 0 on the first tick after the task's "
    "target was set, then one more each tick",
)
ARMS = Key("/arms/state", "DualArmState", "latest state m_t of both end-effectors")
ESTOP = Key("/safety/estop", "bool", "whether the emergency stop is pressed")
HARDWARE_FAULT = Key(
    "/safety/hardware_fault",
    "str",
    "a fault the hardware reports of itself (a lost link, a controller's fault code), '' if none",
)
FRAME = Key("/camera/frame", "RgbdFrame | None", "latest RGB-D frame, None before the first")
ESTIMATE = Key(
    "/fabric/estimate",
    "FabricEstimate | None",
    "latest fabric estimate (V̂, E_t, ē, Φ, pose error, occlusion), None before the first",
)
ESTIMATE_AGE = Key(
    "/fabric/estimate_age",
    "float",
    "time since the latest estimate's capture, s; since the first tick while there is none",
)
TARGET = Key("/task/target", "np.ndarray", "(N, 3) flat target mesh V* in Σw, m")
REQUEST = Key(
    "/command/request",
    "CommandRequest | None",
    "the command an action leaf asks for this tick; consumed (reset to None) by SendArmCommand",
)
SENT = Key("/command/sent", "DualArmCommand", "safe command the controller sent this tick")
PHASE = Key("/episode/phase", "str", "phase of the leaf that commanded this tick")
FAULT = Key("/safety/fault", "str", "latched safety fault, '' while there is none")
GRASPS = Key("/handoff/grasp_points", "np.ndarray | None", "(2, 2) chosen grasp points xy, m")
STALLS = Key(
    "/episode/stalls",
    "tuple[str, ...]",
    "each time a phase gave up for lack of progress: sim time, phase and why; () while none has",
)
PLACEMENTS = Key(
    "/episode/placements",
    "tuple[PlacementCheck, ...]",
    "each check of the released panel with the pads home: time, what was measured, the verdict",
)

ALL_KEYS = (
    TIME, TICK, ARMS, ESTOP, HARDWARE_FAULT, FRAME, ESTIMATE, ESTIMATE_AGE, TARGET,
    REQUEST, SENT, PHASE, FAULT, GRASPS, STALLS, PLACEMENTS,
)  # fmt: skip


def attach(
    behaviour: py_trees.behaviour.Behaviour,
    reads: Iterable[Key] = (),
    writes: Iterable[Key] = (),
) -> py_trees.blackboard.Client:
    """Attach a blackboard client to ``behaviour`` with access to exactly these keys."""
    client = behaviour.attach_blackboard_client(name=behaviour.name)
    register(client, reads, writes)
    return client


def register(
    client: py_trees.blackboard.Client, reads: Iterable[Key] = (), writes: Iterable[Key] = ()
) -> None:
    """Register read access to ``reads`` and write access to ``writes`` on ``client``."""
    writes = tuple(writes)
    for key in reads:
        if key in writes:
            continue
        client.register_key(key=key.name, access=py_trees.common.Access.READ)
    for key in writes:
        client.register_key(key=key.name, access=py_trees.common.Access.WRITE)


def read(client: py_trees.blackboard.Client, key: Key, default: Any = None) -> Any:
    """The value of ``key``, or ``default`` while nobody has written it yet."""
    return client.get(key.name) if client.exists(key.name) else default


def write(client: py_trees.blackboard.Client, key: Key, value: Any) -> None:
    """Write ``value`` to ``key``."""
    client.set(key.name, value)
