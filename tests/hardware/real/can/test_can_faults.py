"""Every bus fault against the emulated cell while the pads press: detected, then made safe."""

import re
from dataclasses import replace

import numpy as np
import pytest
from conftest import drive

from hardware.real.can.bus_faults import (
    DIRECTIONS,
    TO_CONTROLLER,
    BusFaultConfig,
    BusOff,
    ControllerEstop,
    ControllerFault,
    ErrorPassive,
    FrameCorruption,
    FrameDelay,
    FrameLoss,
    FrameReorder,
    HeartbeatStop,
)
from hardware.real.can.emulated_cell import EmulatedCanCellConfig
from hardware.real.can.protocol import FaultCode, Mode
from hardware.sim.physics import PhysicsConfig

START_S = 0.5  # every fault begins after the link is up and the pads press
SAFE_WITHIN_S = 0.5  # both pads must be off the fabric this long after detection
WATCH_S = 0.2  # the commands the controller receives are watched at least this long after it
GRACE_S = 0.05  # commands already on their way at detection (no case delays commands)
OFF_FABRIC_N = 0.5
SETTLE_S = 0.5  # how long a harmless disturbance is watched after it ends
CELL = {
    # pads that start 1.5 cm above the table press by 0.4 s (from the default 5 cm: by 0.9 s)
    "physics": PhysicsConfig(hover_height_m=0.015),
    # closing needs no lift: the tests look at the pads before
    "can": replace(EmulatedCanCellConfig().can, shutdown_lift_s=0.0),
}


def pad_forces(cell) -> tuple[float, float]:
    """The pads' normal forces in the emulator's world, N."""
    with cell.emulator.lock:
        states = cell.world.arms.read()
    return states.left.fz, states.right.fz


def pads_off(cell) -> bool:
    """Whether both pads are off the fabric."""
    return max(pad_forces(cell)) < OFF_FABRIC_N


def commands_reach_controller(fault) -> bool:
    """Whether the host's commands still reach the controller during ``fault``."""
    if isinstance(fault, FrameLoss | FrameCorruption):
        return not fault.applies_to(TO_CONTROLLER)
    return not isinstance(fault, BusOff)


@pytest.mark.parametrize(
    ("fault", "cause"),
    [
        pytest.param(
            FrameLoss(START_S, direction="to_host"), "no (left|right) arm state", id="loss-to-host"
        ),
        pytest.param(
            FrameLoss(START_S, direction="to_controller"),
            "controller fault COMMAND_TIMEOUT",
            id="loss-to-controller",
        ),
        pytest.param(
            FrameCorruption(START_S, direction="to_host"),
            "bad CAN frames .*wrong checksum",
            id="corruption-to-host",
        ),
        pytest.param(
            FrameCorruption(START_S, direction="to_controller"),
            "controller fault COMMAND_ERRORS",
            id="corruption-to-controller",
        ),
        pytest.param(
            FrameDelay(START_S, delay_s=0.3, direction="to_host"),
            "no (left|right) arm state",
            id="delay-to-host",
        ),
        pytest.param(
            HeartbeatStop(START_S, direction="to_host"),
            "controller heartbeat lost",
            id="heartbeat-stop-to-host",
        ),
        pytest.param(
            HeartbeatStop(START_S, direction="to_controller"),
            "controller fault HOST_HEARTBEAT_LOST",
            id="heartbeat-stop-to-controller",
        ),
        # the sender's refused send or the receiver's look at the bus state, whichever is first
        pytest.param(BusOff(START_S), "bus-off", id="bus-off"),
        pytest.param(ErrorPassive(START_S), "error-passive", id="error-passive"),
        pytest.param(
            ControllerFault(START_S, code=int(FaultCode.DRIVE_FAULT)),
            "controller fault DRIVE_FAULT",
            id="controller-fault",
        ),
        pytest.param(
            ControllerEstop(START_S),
            r"e-stop from the controller \(reason 1\)",
            id="controller-estop",
        ),
        pytest.param(
            FrameReorder(START_S, rate=0.5, direction="to_host"),
            "bad CAN frames .*alive counter .* out of order",
            id="reorder-to-host",
        ),
    ],
)
def test_a_fault_while_pressing_is_detected_and_the_pads_are_lifted(emulated_cell, fault, cause):
    cell = emulated_cell(bus_faults=[fault], **CELL)
    drive(cell, START_S - cell.now() - 0.05)
    assert min(pad_forces(cell)) > 2.0  # pressing when the fault begins

    drive(cell, 1.0, until=lambda: bool(cell.fault()))
    assert re.search(cause, cell.fault()), cell.fault()
    report = cell.bridge.report()
    assert report.fault_at_s >= START_S

    watched_s = report.fault_at_s + WATCH_S
    drive(
        cell,
        report.fault_at_s + SAFE_WITHIN_S - cell.now(),
        until=lambda: pads_off(cell) and cell.now() >= watched_s,
    )
    assert pads_off(cell), pad_forces(cell)

    received = cell.emulator.stats.commands_received()
    late = received[received["time_s"] > report.fault_at_s + GRACE_S]
    assert len(late) > 0 or not commands_reach_controller(fault)
    assert np.all(late["mode"] == Mode.LIFT)
    assert np.all(late["twist"] == 0.0)


@pytest.mark.parametrize(
    "fault",
    [
        pytest.param(FrameLoss(START_S, 0.03), id="loss-both-30-ms"),
        pytest.param(FrameLoss(START_S, 1.5, rate=0.1), id="loss-both-10-percent"),
        pytest.param(FrameDelay(START_S, 1.0, delay_s=0.02), id="delay-both-20-ms"),
    ],
)
def test_brief_or_light_trouble_does_not_stop_the_link(emulated_cell, fault):
    cell = emulated_cell(bus_faults=[fault], **CELL)
    drive(cell, fault.end_s + SETTLE_S - cell.now(), until=lambda: bool(cell.fault()))
    assert cell.fault() == ""
    assert cell.emulator.stats.fault == ""
    assert min(pad_forces(cell)) > 2.0  # still pressing
    kind = BusFaultConfig.get_choice_name(type(fault))
    injected = cell.host_bus.counts
    for direction in DIRECTIONS:
        if fault.applies_to(direction):
            assert injected.get((kind, direction), 0) > 0, injected
