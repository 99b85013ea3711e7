"""Fakes and builders shared by the behaviour-tree tests (no simulator, no models)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import py_trees

from behaviors import keys
from hardware.interfaces import (
    ArmState,
    CameraIntrinsics,
    DualArmCommand,
    DualArmState,
    RgbdFrame,
)
from perception.estimator import FabricEstimate
from perception.metrics import PlanarPoseError

INTRINSICS = CameraIntrinsics.from_fov(8, 6, 60.0, 45.0)


def writer() -> py_trees.blackboard.Client:
    """A client that may write every key of the tree."""
    client = py_trees.blackboard.Client(name="test writer")
    keys.register(client, writes=keys.ALL_KEYS)
    return client


def tick(node: py_trees.behaviour.Behaviour, board: py_trees.blackboard.Client) -> None:
    """Tick ``node`` as the next tick of a tree: one more ``/time/tick`` than the last one."""
    index = keys.read(board, keys.TICK)
    keys.write(board, keys.TICK, 0 if index is None else index + 1)
    node.tick_once()


def dual_state(
    left_fz: float = 0.0,
    right_fz: float = 0.0,
    time: float = 0.0,
    left_xy: tuple[float, float] = (-0.1, 0.0),
    right_xy: tuple[float, float] = (0.1, 0.0),
) -> DualArmState:
    left = ArmState([*left_xy, 0.0], force=[0.0, 0.0, left_fz], timestamp=time)
    right = ArmState([*right_xy, 0.0], force=[0.0, 0.0, right_fz], timestamp=time)
    return DualArmState(left, right)


def estimate(
    flatness: float = 1.0,
    error: float = 0.0,
    theta: float = 0.0,
    timestamp: float = 0.0,
) -> FabricEstimate:
    """An estimate with the given Φ, ‖ē‖ (along x) and θ; the mesh itself is a dummy."""
    vertices = np.zeros((3, 3))
    return FabricEstimate(
        vertices=vertices,
        errors=vertices,
        mean_error=np.array([error, 0.0, 0.0]),
        flatness=flatness,
        pose_error=PlanarPoseError(error, 0.0, theta),
        occlusion_fraction=0.0,
        timestamp=timestamp,
    )


def frame(time: float) -> RgbdFrame:
    """A frame captured at ``time``; frames of different times differ, like a live camera's."""
    rgb = np.zeros((INTRINSICS.height, INTRINSICS.width, 3), dtype=np.uint8)
    depth = np.full((INTRINSICS.height, INTRINSICS.width), 1.0 + time, dtype=np.float32)
    return RgbdFrame(rgb, depth, INTRINSICS, np.eye(4), time)


class Clock:
    """A settable tick clock."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class FakeArms:
    """Returns ``state`` (stamped with the clock) and records what it is sent."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.state = dual_state()
        self.frozen_at: float | None = None  # stamp the states with this time (a stale link)
        self.failing = False  # read() raises (a dropped link)
        self.sent: list[DualArmCommand] = []

    def read(self) -> DualArmState:
        if self.failing:
            raise ConnectionError("arm link down")
        t = self.clock() if self.frozen_at is None else self.frozen_at
        return DualArmState(
            replace(self.state.left, timestamp=t), replace(self.state.right, timestamp=t)
        )

    def send(self, command: DualArmCommand) -> None:
        self.sent.append(command)


class FakeCamera:
    """Frames stamped with the clock; ``read()`` raises while ``failing``."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.failing = False

    def read(self) -> RgbdFrame:
        if self.failing:
            raise TimeoutError("no frame within 100 ms")
        return frame(self.clock())


class ScriptedEstimator:
    """Returns ``next`` (stamped with the call time), or None while ``next`` is None.

    Records the time and the target of every call.
    """

    def __init__(self) -> None:
        self.next: FabricEstimate | None = None
        self.calls: list[float] = []
        self.targets: list[np.ndarray] = []

    def reset(self) -> None:
        self.calls.clear()
        self.targets.clear()

    def estimate(self, frame, arms, time, target):
        self.calls.append(time)
        self.targets.append(target)
        return None if self.next is None else replace(self.next, timestamp=time)


class RecordingPolicy:
    """A coarse policy that always asks for ``action`` and records what it saw."""

    def __init__(self, action: DualArmCommand | None = None) -> None:
        self.action = action or DualArmCommand.from_vector([0.01, 0, 0, 3.0, -0.01, 0, 0, 3.0])
        self.resets = 0
        self.observations = []

    def reset(self) -> None:
        self.resets += 1

    def act(self, observation):
        self.observations.append(observation)
        return self.action


@dataclass(frozen=True)
class _Filtered:
    reason: str = "passed through"


@dataclass(frozen=True)
class _Step:
    command: DualArmCommand
    safety: _Filtered = _Filtered()


class PassThroughController:
    """A DualArmController stand-in that returns the request unchanged and counts steps."""

    def __init__(self) -> None:
        self.requests: list[DualArmCommand] = []
        self.grasp_spans: list[tuple[float, float] | None] = []

    def reset(self) -> None:
        self.requests.clear()
        self.grasp_spans.clear()

    def step(self, requested: DualArmCommand, state: DualArmState, grasp_span=None) -> _Step:
        self.requests.append(requested)
        self.grasp_spans.append(grasp_span)
        return _Step(requested)


class HoldingController:
    """A controller whose safety filter refuses every motion (zero twists, forces kept)."""

    def reset(self) -> None:
        pass

    def step(self, requested, state, grasp_span=None):
        held = DualArmCommand.from_vector(requested.as_vector() * [0, 0, 0, 1, 0, 0, 0, 1])
        return _Step(held)
