"""IsSafetyStopRequired, violation by violation, each limit crossed both ways."""

from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from behavior_fakes import dual_state, estimate, frame, writer

from behaviors import keys
from behaviors.conditions.is_safety_stop_required import IsSafetyStopRequired
from behaviors.config import SafetyConfig
from hardware.interfaces import DualArmState, RgbdFrame
from perception.estimator import FabricEstimate

LIMITS = SafetyConfig()
NOW = 10.0
NAN, INF = float("nan"), float("inf")


def camera_frame(time: float, depth: float = 1.0, colour: int = 0) -> RgbdFrame:
    """A frame stamped ``time`` whose image is ``depth`` and ``colour`` everywhere."""
    plain = frame(time)
    return replace(
        plain,
        depth=np.full_like(plain.depth, depth),
        rgb=np.full_like(plain.rgb, colour),
    )


@dataclass
class Scene:
    """What Sense2BB wrote this tick; the defaults violate nothing."""

    now: float = NOW
    estop: bool = False
    hardware_fault: str = ""
    arms: DualArmState | None = field(default_factory=lambda: dual_state(5.0, 5.0, NOW))
    frame: RgbdFrame | None = field(default_factory=lambda: camera_frame(NOW))
    estimate: FabricEstimate | None = field(default_factory=lambda: estimate(timestamp=NOW))
    estimate_age: float = 0.0

    def write(self) -> None:
        bb = writer()
        keys.write(bb, keys.TIME, self.now)
        keys.write(bb, keys.ESTOP, self.estop)
        keys.write(bb, keys.HARDWARE_FAULT, self.hardware_fault)
        keys.write(bb, keys.ARMS, self.arms)
        keys.write(bb, keys.FRAME, self.frame)
        keys.write(bb, keys.ESTIMATE, self.estimate)
        keys.write(bb, keys.ESTIMATE_AGE, self.estimate_age)


def arm(side: str, **changes) -> DualArmState:
    """The nominal arm states with ``changes`` to one arm's state."""
    nominal = dual_state(5.0, 5.0, NOW)
    changed = replace(nominal.side(side), **changes)
    return replace(nominal, **{side: changed})


def corrupt(side: str, name: str, index: int, value: float) -> DualArmState:
    """The nominal arm states with one number of one arm set to ``value`` in place.

    ``ArmState`` refuses non-finite values when it is built; a driver that fills its arrays in
    place can still hand one over.
    """
    states = dual_state(5.0, 5.0, NOW)
    getattr(states.side(side), name)[index] = value
    return states


def fault_of(scene: Scene, config: SafetyConfig = LIMITS) -> str:
    """The fault one evaluation of a fresh condition finds in ``scene`` ('' for none)."""
    scene.write()
    condition = IsSafetyStopRequired(config)
    required = condition()
    reader = writer()
    assert required == bool(condition.fault)
    assert keys.read(reader, keys.FAULT) == condition.fault
    return condition.fault


F, A, T = LIMITS.max_force_n, LIMITS.max_arm_age_s, LIMITS.max_frame_age_s
E, G = LIMITS.max_estimate_age_s, LIMITS.estimate_grace_s
NON_FINITE_ESTIMATE = replace(estimate(timestamp=NOW), vertices=np.full((3, 3), np.nan))

CASES = {
    "nominal": (Scene(), ""),
    "e-stop": (Scene(estop=True), "e-stop pressed"),
    "e-stop before a force violation": (
        Scene(estop=True, arms=dual_state(F + 5, 0.0, NOW)),
        "e-stop pressed",
    ),
    # the hardware's own fault: it names the stop, after the e-stop and before everything else
    "hardware fault": (
        Scene(hardware_fault="CAN: controller heartbeat lost for 120 ms (limit 100 ms)"),
        "CAN: controller heartbeat lost for 120 ms (limit 100 ms)",
    ),
    "e-stop before a hardware fault": (
        Scene(estop=True, hardware_fault="CAN: controller bus-off"),
        "e-stop pressed",
    ),
    "hardware fault before a force violation": (
        Scene(hardware_fault="CAN: controller bus-off", arms=dual_state(F + 5, 0.0, NOW)),
        "CAN: controller bus-off",
    ),
    # force magnitude on each pad: below, at, above the limit, normal and lateral
    "left pad just below the force limit": (Scene(arms=dual_state(F - 0.1, 0.0, NOW)), ""),
    "left pad at the force limit": (Scene(arms=dual_state(F, 0.0, NOW)), ""),
    "left pad just over the force limit": (
        Scene(arms=dual_state(F + 0.1, 0.0, NOW)),
        "left pad force 20.1 N over 20.0 N",
    ),
    "right pad just below the force limit": (Scene(arms=dual_state(0.0, F - 0.1, NOW)), ""),
    "right pad at the force limit": (Scene(arms=dual_state(0.0, F, NOW)), ""),
    "right pad just over the force limit": (
        Scene(arms=dual_state(0.0, F + 0.1, NOW)),
        "right pad force 20.1 N over 20.0 N",
    ),
    "sideways force at the limit": (Scene(arms=arm("left", force=[12.0, -16.0, 0.0])), ""),
    "sideways force just over the limit": (
        Scene(arms=arm("right", force=[0.0, F + 0.1, 0.0])),
        "right pad force 20.1 N over 20.0 N",
    ),
    "each component below the limit, the magnitude over it": (
        Scene(arms=arm("left", force=[15.0, 0.0, 14.0])),
        "left pad force 20.5 N over 20.0 N",
    ),
    # arm state: missing, non-finite (force, pose, torque), stale
    "no arm state": (Scene(arms=None), "no arm state"),
    "non-finite left force": (
        Scene(arms=corrupt("left", "force", 0, NAN)),
        "non-finite left arm state",
    ),
    "non-finite right force": (
        Scene(arms=corrupt("right", "force", 2, INF)),
        "non-finite right arm state",
    ),
    "non-finite left position": (
        Scene(arms=corrupt("left", "position", 1, NAN)),
        "non-finite left arm state",
    ),
    "non-finite right position": (
        Scene(arms=corrupt("right", "position", 0, -INF)),
        "non-finite right arm state",
    ),
    "non-finite left orientation": (
        Scene(arms=corrupt("left", "orientation", 2, NAN)),
        "non-finite left arm state",
    ),
    "non-finite right orientation": (
        Scene(arms=corrupt("right", "orientation", 0, NAN)),
        "non-finite right arm state",
    ),
    "non-finite right torque": (
        Scene(arms=corrupt("right", "torque", 1, NAN)),
        "non-finite right arm state",
    ),
    "left arm state just younger than the limit": (
        Scene(arms=arm("left", timestamp=NOW - A + 0.01)),
        "",
    ),
    "left arm state at the age limit": (Scene(arms=arm("left", timestamp=NOW - A)), ""),
    "left arm state just older than the limit": (
        Scene(arms=arm("left", timestamp=NOW - A - 0.01)),
        "left arm state 0.26 s old (limit 0.25 s)",
    ),
    "right arm state just older than the limit": (
        Scene(arms=arm("right", timestamp=NOW - A - 0.01)),
        "right arm state 0.26 s old (limit 0.25 s)",
    ),
    "arm state with a non-finite timestamp": (
        Scene(arms=arm("right", timestamp=NAN)),
        "right arm state nan s old (limit 0.25 s)",
    ),
    # camera frame: missing, stale
    "no camera frame": (Scene(frame=None), "no camera frame"),
    "camera frame just younger than the limit": (
        Scene(frame=camera_frame(NOW - T + 0.01)),
        "",
    ),
    "camera frame at the age limit": (Scene(frame=camera_frame(NOW - T)), ""),
    "camera frame just older than the limit": (
        Scene(frame=camera_frame(NOW - T - 0.01)),
        "camera frame 1.01 s old (limit 1.0 s)",
    ),
    "camera frame with a non-finite timestamp": (
        Scene(frame=camera_frame(NAN)),
        "camera frame nan s old (limit 1.0 s)",
    ),
    # fabric estimate: non-finite, stale, missing past the start-up grace time
    "non-finite estimate": (Scene(estimate=NON_FINITE_ESTIMATE), "non-finite fabric estimate"),
    "estimate just younger than the limit": (Scene(estimate_age=E - 0.01), ""),
    "estimate at the age limit": (Scene(estimate_age=E), ""),
    "estimate just older than the limit": (
        Scene(estimate_age=E + 0.01),
        "fabric estimate 1.01 s old (limit 1.0 s)",
    ),
    "estimate with a non-finite age": (
        Scene(estimate_age=NAN),
        "fabric estimate nan s old (limit 1.0 s)",
    ),
    "no estimate yet, older than the age limit but within the grace time": (
        Scene(estimate=None, estimate_age=E + 0.01),
        "",
    ),
    "no estimate just before the grace time ends": (
        Scene(estimate=None, estimate_age=G - 0.01),
        "",
    ),
    "no estimate when the grace time ends": (Scene(estimate=None, estimate_age=G), ""),
    "no estimate just after the grace time": (
        Scene(estimate=None, estimate_age=G + 0.01),
        "no fabric estimate 5.01 s after start (limit 5.0 s)",
    ),
    "no estimate and a non-finite age": (
        Scene(estimate=None, estimate_age=NAN),
        "no fabric estimate nan s after start (limit 5.0 s)",
    ),
}


@pytest.mark.parametrize("case", CASES)
def test_each_violation_and_each_limit_from_either_side(case):
    scene, expected = CASES[case]
    assert fault_of(scene) == expected


def test_the_limits_come_from_the_config():
    tight = SafetyConfig(max_force_n=5.0)
    assert fault_of(Scene(), tight) == ""  # 5 N is at the tighter limit
    assert (
        fault_of(Scene(arms=dual_state(5.5, 0.0, NOW)), tight) == "left pad force 5.5 N over 5.0 N"
    )


def test_a_fault_latches_and_keeps_its_first_reason():
    condition = IsSafetyStopRequired(LIMITS)
    reader = writer()
    script = [
        (Scene(arms=dual_state(F - 0.1, 0.0, NOW)), ""),
        (Scene(arms=dual_state(F + 0.1, 0.0, NOW)), "left pad force 20.1 N over 20.0 N"),
        (Scene(arms=dual_state(F - 0.1, 0.0, NOW)), "left pad force 20.1 N over 20.0 N"),
        (Scene(estop=True), "left pad force 20.1 N over 20.0 N"),  # a second cause: first kept
        (Scene(), "left pad force 20.1 N over 20.0 N"),  # every cause cleared: still stopped
    ]
    for tick, (scene, expected) in enumerate(script):
        scene.write()
        assert condition() == bool(expected), tick
        assert keys.read(reader, keys.FAULT) == expected, tick


def tick_camera(condition: IsSafetyStopRequired, image: RgbdFrame) -> str:
    """Evaluate ``condition`` on a nominal tick at the image's time that sees ``image``."""
    now = image.timestamp
    Scene(
        now=now,
        arms=dual_state(5.0, 5.0, now),
        frame=image,
        estimate=estimate(timestamp=now),
    ).write()
    condition()
    return condition.fault


def test_a_camera_repeating_its_image_with_new_timestamps_is_frozen():
    condition = IsSafetyStopRequired(LIMITS)
    frozen_since = "camera image unchanged for 1.05 s (limit 1.0 s)"
    script = [
        (camera_frame(0.0, depth=1.0), ""),
        (camera_frame(0.5, depth=1.0), ""),
        (camera_frame(0.95, depth=1.0), ""),
        (camera_frame(1.0, depth=1.001), ""),  # a new image: its time starts again
        (camera_frame(1.5, depth=1.001), ""),
        (camera_frame(2.0, depth=1.001), ""),  # unchanged for the limit exactly
        (camera_frame(2.05, depth=1.001), frozen_since),
        (camera_frame(2.1, depth=1.002), frozen_since),  # moving again: the stop stays latched
    ]
    for image, expected in script:
        assert tick_camera(condition, image) == expected, image.timestamp


@pytest.mark.parametrize(
    "changes",
    [
        pytest.param(lambda t, k: camera_frame(t, depth=1.0 + 0.001 * (k % 2)), id="depth"),
        pytest.param(lambda t, k: camera_frame(t, colour=k % 2), id="colour"),
    ],
)
def test_an_image_that_changes_in_depth_or_colour_alone_is_not_frozen(changes):
    condition = IsSafetyStopRequired(LIMITS)
    for k in range(60):  # 3 s at 20 Hz
        assert tick_camera(condition, changes(k * 0.05, k)) == "", k


def test_frozen_time_is_frame_time_so_a_frame_read_again_is_not_frozen():
    # ticks faster than the camera see the same frame again; only its age grows
    condition = IsSafetyStopRequired(SafetyConfig(max_frozen_frame_s=0.5))
    image = camera_frame(0.0)
    for now in (0.0, 0.5, 0.75, 1.0):
        Scene(now=now, arms=dual_state(5.0, 5.0, now), frame=image).write()
        assert not condition(), now


def test_the_grace_time_applies_until_the_first_estimate_then_the_age_limit():
    condition = IsSafetyStopRequired(LIMITS)
    reader = writer()
    script = [  # (time since the first tick, estimate capture time or None, expected fault)
        (0.0, None, ""),
        (E + 0.5, None, ""),  # no estimate after longer than the age limit: warming up
        (3.0, 3.0, ""),  # the first estimate
        (3.0 + E, 3.0, ""),
        (3.0 + E + 0.25, 3.0, "fabric estimate 1.25 s old (limit 1.0 s)"),
        (3.5 + E, 4.5, "fabric estimate 1.25 s old (limit 1.0 s)"),  # fresh again: latched
    ]
    for now, captured, expected in script:
        Scene(
            now=now,
            arms=dual_state(5.0, 5.0, now),
            frame=camera_frame(now, depth=1.0 + now),
            estimate=None if captured is None else estimate(timestamp=captured),
            estimate_age=now if captured is None else now - captured,
        ).write()
        assert condition() == bool(expected), now
        assert keys.read(reader, keys.FAULT) == expected, now


def test_the_new_limits_are_validated():
    for name in ("estimate_grace_s", "max_frozen_frame_s"):
        for bad in (0.0, -1.0, INF, NAN):
            with pytest.raises(ValueError, match=name):
                SafetyConfig(**{name: bad})


def test_an_age_at_its_limit_up_to_rounding_passes():
    # 0.5 s + 1.0 s of 20 Hz ticks summed in floating point: 1.0000000000000009 s of age
    now = sum([0.05] * 30)
    assert now - 0.5 > 1.0
    assert fault_of(Scene(now=now, frame=camera_frame(0.5), arms=dual_state(5.0, 5.0, now))) == ""
    late = Scene(now=now + 1e-6, frame=camera_frame(0.5), arms=dual_state(5.0, 5.0, now))
    assert "camera frame" in fault_of(late)
