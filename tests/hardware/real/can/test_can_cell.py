"""The real CAN cell (``cell.type: can``), with the controller emulator as the controller."""

import gc
import time
import uuid
from dataclasses import dataclass

import can
import pytest
from conftest import CONTROL_PERIOD_S, PRESS, pad_laws

from hardware.cell import CameraDriverConfig, CameraPose, Cell, EpisodeStart
from hardware.interfaces import RgbdCamera
from hardware.real.can.bridge import CanLinkConfig
from hardware.real.can.cell import CanCell, CanCellConfig
from hardware.real.can.emulator import ControllerEmulator
from hardware.sim import shapes
from hardware.sim.camera import CameraConfig, SimCamera, StaticScene
from hardware.sim.world import SimWorld, SimWorldConfig


@CameraDriverConfig.register_subclass("test-table-camera")
@dataclass(frozen=True)
class TableCameraConfig(CameraDriverConfig):
    """A simulated camera looking at a bare table: a camera driver for these tests."""

    def build(self, clock=None) -> RgbdCamera:
        return SimCamera(CameraConfig(), StaticScene((shapes.table((1.6, 1.2)),)))


def test_a_can_cell_needs_a_calibrated_camera_driver_and_says_which_exist(template):
    with pytest.raises(ValueError, match="needs a camera driver .camera.type.; registered: "):
        CanCellConfig().build(template, pad_laws(), 1.0 / CONTROL_PERIOD_S, seed=0)
    with pytest.raises(ValueError, match="camera.pose: the camera is not calibrated; run `rtff"):
        CanCellConfig(camera=TableCameraConfig()).build(
            template, pad_laws(), 1.0 / CONTROL_PERIOD_S, seed=0
        )
    with pytest.raises(ValueError, match="pad_radius_m must be finite and > 0"):
        CanCellConfig(camera=TableCameraConfig(pose=CameraPose()), pad_radius_m=0.0)


def test_a_can_cell_drives_a_controller_on_its_bus_and_lifts_the_pads_when_closed(template):
    channel = f"rtff-test-{uuid.uuid4().hex}"
    world = SimWorld(SimWorldConfig(), template, pad_laws())
    world.reset(seed=0)
    world.arms.connect()
    started = time.monotonic()
    controller_bus = can.Bus(interface="virtual", channel=channel)
    emulator = ControllerEmulator(world, controller_bus, lambda: time.monotonic() - started)
    config = CanCellConfig(
        can=CanLinkConfig(interface="virtual", channel=channel),
        camera=TableCameraConfig(pose=CameraPose()),
    )
    cell = config.build(template, pad_laws(), 1.0 / CONTROL_PERIOD_S, seed=0)
    assert isinstance(cell, CanCell) and isinstance(cell, Cell)
    assert cell.realtime and cell.observer is None
    gc.collect()
    gc.freeze()
    emulator.start()
    try:
        cell.start(EpisodeStart())
        for _ in range(25):
            cell.arms.send(PRESS)
            time.sleep(CONTROL_PERIOD_S)
        state = cell.arms.read()
        assert state.left.fz > 2.0 and state.right.fz > 2.0
        assert cell.fault() == ""
        assert cell.camera.read().depth.shape == (480, 640)
        link = cell.report()["link"]
        assert link["interface"] == "virtual" and link["round_trips"] > 0
        cell.close()
        time.sleep(0.2)
        with emulator.lock:
            forces = [world.arms.read().left.fz, world.arms.read().right.fz]
        assert max(forces) < 0.5
        assert cell.report() == {}  # closed
    finally:
        emulator.stop()
        controller_bus.shutdown()
        gc.unfreeze()
