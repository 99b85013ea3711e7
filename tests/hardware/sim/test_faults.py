"""The simulated cell's sensor faults: each kind injected between fake devices and the reader."""

import numpy as np
import pytest

from control.impedance import ImpedanceController
from hardware.cell import EpisodeStart
from hardware.faults import FaultWindow
from hardware.interfaces import (
    ArmState,
    CameraIntrinsics,
    DualArm,
    DualArmCommand,
    DualArmState,
    RgbdCamera,
    RgbdFrame,
)
from hardware.sim.cell import SimCellConfig
from hardware.sim.faults import (
    ArmNaN,
    ArmSilent,
    CameraDrop,
    CameraFreeze,
    DepthHoles,
    FaultyCamera,
    FaultyDualArm,
    ForceSpike,
)

INTRINSICS = CameraIntrinsics.from_fov(40, 30, 60.0, 45.0)
PERIOD = 0.05
T, F = True, False


class Clock:
    """Sim time that the test advances tick by tick."""

    def __init__(self) -> None:
        self.time = 0.0

    def __call__(self) -> float:
        return self.time

    def tick(self) -> None:
        self.time = round(self.time + PERIOD, 9)


class FakeCamera:
    """A camera whose every frame differs: depth 1 m plus the time, stamped with the time."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.reads = 0
        self.connected = False

    def connect(self):
        self.connected = True

    def is_connected(self):
        return self.connected

    def disconnect(self):
        self.connected = False

    def read(self) -> RgbdFrame:
        self.reads += 1
        now = self.clock()
        depth = np.full((30, 40), 1.0 + now, np.float32)
        rgb = np.full((30, 40, 3), self.reads % 256, np.uint8)
        return RgbdFrame(rgb, depth, INTRINSICS, np.eye(4), now)


class FakeArms:
    """Two arms pressing with 3 N at fixed places, stamped with the time; records commands."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.reads = 0
        self.sent: list[DualArmCommand] = []

    def connect(self):
        pass

    def is_connected(self):
        return True

    def disconnect(self):
        pass

    def read(self) -> DualArmState:
        self.reads += 1
        now = self.clock()
        return DualArmState(
            ArmState([-0.1, 0.0, 0.01], force=[0.0, 0.0, 3.0], timestamp=now),
            ArmState([0.1, 0.0, 0.01], force=[0.0, 0.0, 3.0], timestamp=now),
        )

    def send(self, command: DualArmCommand) -> None:
        self.sent.append(command)


def camera(faults, mask=None, seed=0):
    clock = Clock()
    fabric = np.zeros((30, 40), bool) if mask is None else mask
    inner = FakeCamera(clock)
    return clock, inner, FaultyCamera(inner, faults, clock, lambda: fabric, seed)


def arms(faults):
    clock = Clock()
    inner = FakeArms(clock)
    return clock, inner, FaultyDualArm(inner, faults, clock)


def test_a_window_is_active_from_its_start_up_to_its_end():
    window = FaultWindow(start_s=1.0, duration_s=0.2)
    assert window.end_s == pytest.approx(1.2)
    assert [window.active(t) for t in (0.95, 1.0, 1.15, 1.2, 1.25)] == [F, T, T, F, F]
    lasting = FaultWindow(start_s=0.5)
    assert lasting.end_s == np.inf and lasting.active(1e6) and not lasting.active(0.45)
    assert FaultWindow(start_s=0.1 + 0.2).active(0.3)  # float rounding of the tick times


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        (lambda: FaultWindow(start_s=-0.1), "start_s must be finite and >= 0"),
        (lambda: FaultWindow(start_s=float("nan")), "start_s must be finite and >= 0"),
        (lambda: FaultWindow(duration_s=0.0), "duration_s must be finite and > 0"),
        (lambda: FaultWindow(duration_s=float("inf")), "duration_s must be finite and > 0"),
        (lambda: DepthHoles(holes=0), "holes must be an integer >= 1"),
        (lambda: DepthHoles(radius_px=-1.0), "radius_px must be finite and > 0"),
        (lambda: DepthHoles(fill="inf"), "fill must be 'zero' or 'nan'"),
        (lambda: ArmNaN(side="middle"), "side must be one of left, right"),
        (lambda: ArmNaN(signal="torque"), "signal must be 'force', 'position' or 'orientation'"),
        (lambda: ForceSpike(force_n=0.0), "force_n must be finite and > 0"),
        (lambda: ArmSilent(side="up", start_s=1.0), "side must be one of left, right"),
    ],
)
def test_bad_faults_are_refused_with_the_field_and_the_constraint(fault, message):
    with pytest.raises(ValueError, match=message):
        fault()


def test_a_dropped_camera_returns_its_last_frame_until_the_drop_clears():
    clock, inner, faulty = camera([CameraDrop(start_s=0.1, duration_s=0.1)])
    frames = []
    for _ in range(5):
        frames.append(faulty.read())
        clock.tick()
    assert [f.timestamp for f in frames] == pytest.approx([0.0, 0.05, 0.05, 0.05, 0.2])
    assert frames[2] is frames[1] and frames[3] is frames[1]  # no new frame: the old one ages
    assert inner.reads == 3  # nothing was read from the camera during the drop


def test_a_drop_from_the_start_lets_the_first_frame_through():
    clock, _, faulty = camera([CameraDrop()])
    first = faulty.read()
    clock.tick()
    assert faulty.read() is first and first.timestamp == 0.0


def test_a_frozen_camera_repeats_its_image_with_new_timestamps():
    clock, _, faulty = camera([CameraFreeze(start_s=0.1)])
    frames = []
    for _ in range(4):
        frames.append(faulty.read())
        clock.tick()
    assert [f.timestamp for f in frames] == pytest.approx([0.0, 0.05, 0.1, 0.15])
    for frame in frames[2:]:
        np.testing.assert_array_equal(frame.depth, frames[1].depth)
        np.testing.assert_array_equal(frame.rgb, frames[1].rgb)
    assert not np.array_equal(frames[1].depth, frames[0].depth)


@pytest.mark.parametrize("fill", ["zero", "nan"])
def test_depth_holes_fall_on_the_fabric_and_are_seeded(fill):
    mask = np.zeros((30, 40), bool)
    mask[10:20, 10:30] = True
    fault = DepthHoles(start_s=0.05, holes=4, radius_px=2.0, fill=fill)
    clock, _, faulty = camera([fault], mask, seed=3)
    before = faulty.read()
    clock.tick()
    holed = faulty.read()
    assert np.all(np.isfinite(before.depth)) and np.all(before.depth > 0)
    hole = (holed.depth == 0) if fill == "zero" else np.isnan(holed.depth)
    assert 13 <= hole.sum() <= 4 * 13  # one to four (overlapping) discs of radius 2
    assert np.all(_grown(mask, 2)[hole])  # centred on the fabric
    np.testing.assert_array_equal(holed.depth[~hole], np.float32(1.0 + PERIOD))
    same_clock, _, same = camera([fault], mask, seed=3)
    same_clock.tick()
    np.testing.assert_array_equal(same.read().depth, holed.depth)  # same seed and time, same holes
    clock.tick()
    later = faulty.read()
    assert not np.array_equal(np.isnan(later.depth) | (later.depth == 0), hole)  # drawn anew


def _grown(mask: np.ndarray, pixels: int) -> np.ndarray:
    """``mask`` grown by ``pixels`` in every direction (a square neighbourhood)."""
    grown = mask.copy()
    for dv in range(-pixels, pixels + 1):
        for du in range(-pixels, pixels + 1):
            grown |= np.roll(np.roll(mask, dv, axis=0), du, axis=1)
    return grown


def test_depth_holes_without_fabric_in_view_change_nothing():
    _, _, faulty = camera([DepthHoles()])
    frame = faulty.read()
    assert np.all(frame.depth > 0)


def test_nan_in_an_arm_reading_reaches_the_reader_on_that_side_only():
    clock, inner, faulty = arms([ArmNaN(start_s=0.05, side="right", signal="position")])
    clean = faulty.read()
    clock.tick()
    state = faulty.read()
    assert np.all(np.isfinite(clean.as_vector()))
    assert np.all(np.isnan(state.right.position)) and np.all(np.isfinite(state.right.force))
    assert np.all(np.isfinite(state.left.as_vector()))
    assert inner.reads == 2
    nan_force = arms([ArmNaN(side="left")])[2].read()
    assert np.all(np.isnan(nan_force.left.force)) and np.all(np.isfinite(nan_force.left.position))
    nan_yaw = arms([ArmNaN(side="left", signal="orientation")])[2].read()
    assert np.isnan(nan_yaw.left.yaw) and np.all(np.isfinite(nan_yaw.left.force))


def test_a_force_spike_adds_to_the_measured_vertical_force_while_it_lasts():
    clock, _, faulty = arms([ForceSpike(start_s=0.05, duration_s=0.05, force_n=25.0)])
    forces = []
    for _ in range(3):
        state = faulty.read()
        forces.append((state.left.fz, state.right.fz))
        clock.tick()
    assert forces == [(3.0, 3.0), (28.0, 3.0), (3.0, 3.0)]


def test_a_silent_arm_reports_its_last_state_again_while_the_other_goes_on():
    clock, inner, faulty = arms([ArmSilent(start_s=0.1, duration_s=0.1, side="left")])
    stamps = []
    for _ in range(5):
        state = faulty.read()
        stamps.append((state.left.timestamp, state.right.timestamp))
        clock.tick()
    np.testing.assert_allclose(
        stamps, [(0.0, 0.0), (0.05, 0.05), (0.05, 0.1), (0.05, 0.15), (0.2, 0.2)]
    )
    assert inner.reads == 5  # read as often as without the fault
    faulty.send(DualArmCommand())
    assert inner.sent == [DualArmCommand()]  # a silent arm still obeys


def test_the_last_reports_are_forgotten_on_reset():
    clock, _, faulty = arms([ArmSilent(side="left")])
    faulty.read()
    faulty.reset()
    clock.tick()
    assert faulty.read().left.timestamp == pytest.approx(PERIOD)  # nothing to repeat yet
    clock_cam, _, cam = camera([CameraDrop()])
    first = cam.read()
    cam.reset()
    clock_cam.tick()
    assert cam.read() is not first


def _cell(template, faults, seed=3):
    laws = (ImpedanceController(), ImpedanceController())
    cell = SimCellConfig(faults=faults).build(template, laws, 20.0, seed)
    cell.start(EpisodeStart(seed=seed))
    return cell


def test_without_faults_the_cell_hands_out_the_worlds_own_devices(template):
    assert SimCellConfig().faults == []
    cell = _cell(template, [])
    assert cell.camera is cell.world.camera and cell.arms is cell.world.arms


def test_the_sim_cell_injects_its_faults_on_sim_time(template):
    faults = [DepthHoles(holes=5, radius_px=6.0), ArmSilent(start_s=0.1, side="right")]
    cell = _cell(template, faults)
    assert isinstance(cell.camera, RgbdCamera) and isinstance(cell.arms, DualArm)
    holed, clean = cell.camera.read(), cell.world.camera.read()  # a frame is pure in sim time
    changed = holed.depth != clean.depth
    assert changed.any() and np.all(holed.depth[changed] == 0)
    assert np.all(_grown(cell.world.truth.fabric_mask(), 6)[changed])
    for _ in range(4):
        state = cell.arms.read()
        cell.advance()
    assert state.left.timestamp == pytest.approx(0.15) and state.right.timestamp == 0.05
