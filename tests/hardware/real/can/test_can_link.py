"""The host's CAN bridge against the controller emulator, on python-can's virtual bus."""

import time
import uuid

import numpy as np
import pytest
from conftest import CONTROL_PERIOD_S, drive, ramp_profile

from hardware.interfaces import ArmCommand, DualArmCommand
from hardware.real.can.bridge import ArmLinkError, CanDualArm, CanLinkConfig
from hardware.real.can.emulated_cell import EmulatedCanCellConfig
from hardware.real.can.emulator import EmulatorConfig
from hardware.real.can.protocol import ControllerState, Mode
from hardware.sim.faults import CameraDrop


def test_a_healthy_link_presses_both_pads_and_measures_itself(emulated_cell):
    cell = emulated_cell()
    drive(cell, 1.0)
    state = cell.arms.read()
    assert cell.fault() == ""
    assert state.left.fz > 2.0 and state.right.fz > 2.0  # pressing through the emulator
    report = cell.bridge.report()
    assert report.frames_lost == 0 and report.bad_frames == 0
    assert report.round_trips > 0 and 0 < report.round_trip_ms[0] <= report.round_trip_ms[1]
    assert 0 < report.bus_load < 1
    received = cell.emulator.stats.commands_received()
    # every command sample the sender streamed reached the controller, in order, both arms
    assert abs(len(received) - 2 * report.sender_periods) <= 4
    assert np.all(np.diff(received["time_s"]) >= 0)
    assert set(received["side"]) == {0, 1}
    assert Mode.PRESS in set(received["mode"])


def test_each_profile_sample_reaches_the_controller_in_order_then_the_last_is_held(
    emulated_cell,
):
    cell = emulated_cell()
    ramp = ramp_profile(0.01)
    cell.arms.send(DualArmCommand(ArmCommand(profile=ramp), ArmCommand(profile=-ramp)))
    time.sleep(3 * CONTROL_PERIOD_S)
    received = cell.emulator.stats.commands_received()
    left = received["twist"][received["side"] == 0, 0]
    moving = left[np.nonzero(left)[0][0] :]  # from the first sample of the ramp on
    np.testing.assert_allclose(moving[: len(ramp)], ramp[:, 0], atol=2e-5)  # 4e-5 m/s steps
    np.testing.assert_allclose(moving[len(ramp) :], ramp[-1, 0], atol=2e-5)  # then held
    assert len(moving) > len(ramp)
    right = received["twist"][received["side"] == 1, 0]
    assert right.min() == pytest.approx(-ramp[-1, 0], abs=2e-5)


def test_state_is_stamped_on_the_cell_clock_with_its_oldest_part(emulated_cell):
    cell = emulated_cell()
    first = cell.arms.read()
    time.sleep(0.1)
    second = cell.arms.read()
    now = cell.now()
    assert first.left.timestamp < second.left.timestamp <= now
    assert now - second.right.timestamp < 0.1


def test_disconnect_lifts_the_pads_stops_the_heartbeat_and_closes_the_bus(emulated_cell):
    cell = emulated_cell()
    drive(cell, 1.2)
    assert cell.arms.read().left.fz > 2.0
    cell.bridge.disconnect()
    received = cell.emulator.stats.commands_received()
    assert set(received["mode"][-20:]) == {Mode.LIFT}  # it lifted before it let go
    time.sleep(0.3)
    assert cell.emulator.state == ControllerState.HOLDING  # the SHUTDOWN heartbeat was heard
    with cell.emulator.lock:
        forces = [state.fz for state in cell.world.arms.read().__dict__.values()]
    assert max(forces) < 0.5  # off the fabric
    assert not cell.bridge.is_connected()
    with pytest.raises(ArmLinkError, match="not connected"):
        cell.arms.read()
    with pytest.raises(ArmLinkError, match="not connected"):
        cell.arms.send(DualArmCommand())
    cell.bridge.disconnect()  # idempotent


def test_connecting_without_a_controller_says_what_was_heard():
    import can

    channel = f"rtff-test-{uuid.uuid4().hex}"
    link = CanLinkConfig(interface="virtual", channel=channel, connect_timeout_s=0.2)
    bridge = CanDualArm(link, bus_factory=lambda: can.Bus(interface="virtual", channel=channel))
    with pytest.raises(ConnectionError, match=r"within 0.2 s \(heard: nothing\)"):
        bridge.connect()
    assert not bridge.is_connected()


def test_opening_an_interface_that_does_not_exist_fails_in_one_line():
    link = CanLinkConfig(interface="no-such-interface", channel="x")
    with pytest.raises(ConnectionError, match="cannot open CAN interface 'no-such-interface'"):
        link.open_bus()


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"bitrate": 0}, "bitrate must be > 0"),
        ({"state_timeout_s": 0.0}, "state_timeout_s must be finite and > 0"),
        ({"heartbeat_timeout_s": float("nan")}, "heartbeat_timeout_s must be finite"),
        ({"frame_error_limit": 0}, "frame_error_limit must be >= 1"),
        ({"shutdown_lift_s": -1.0}, "shutdown_lift_s must be finite and >= 0"),
        ({"channel": ""}, "interface and channel must be non-empty"),
    ],
)
def test_a_link_config_is_validated(values, message):
    with pytest.raises(ValueError, match=message):
        CanLinkConfig(**values)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"can": CanLinkConfig(interface="pcan", channel="PCAN_USBBUS1")}, "stays on this machine"),
        ({"can": CanLinkConfig(interface="socketcan", channel="can0")}, "vcan channel"),
        ({"realtime": False}, "runs on the wall clock"),
        ({"faults": [CameraDrop(start_s=1.0)]}, "bus_faults"),
    ],
)
def test_an_emulated_cell_config_is_validated(values, message):
    with pytest.raises(ValueError, match=message):
        EmulatedCanCellConfig(**values)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"command_timeout_s": 0.0}, "command_timeout_s must be finite and > 0"),
        ({"heartbeat_timeout_s": float("inf")}, "heartbeat_timeout_s must be finite"),
        ({"frame_error_limit": 0}, "frame_error_limit must be >= 1"),
        ({"max_catch_up_ticks": 0}, "max_catch_up_ticks must be >= 1"),
    ],
)
def test_an_emulator_config_is_validated(values, message):
    with pytest.raises(ValueError, match=message):
        EmulatorConfig(**values)


def test_an_emulated_cell_on_a_vcan_channel_is_accepted():
    config = EmulatedCanCellConfig(can=CanLinkConfig(interface="socketcan", channel="vcan0"))
    assert config.can.channel == "vcan0"
