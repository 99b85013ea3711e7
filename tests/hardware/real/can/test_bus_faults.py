"""Bus faults between two python-can virtual buses: the host's, wrapped, and the controller's."""

import math
import threading
import time
import uuid

import can
import draccus
import pytest

from hardware.real.can.bus_faults import (
    TO_CONTROLLER,
    TO_HOST,
    BusFaultConfig,
    BusOff,
    ControllerEstop,
    ControllerFault,
    ErrorPassive,
    FaultyBus,
    FrameCorruption,
    FrameDelay,
    FrameLoss,
    FrameReorder,
    HeartbeatStop,
)
from hardware.real.can.protocol import FrameError, shipped_protocol

PROTOCOL = shipped_protocol()
TICKS = [round(0.1 * i, 9) for i in range(21)]  # 0.0 to 2.0 s
WINDOW = {"start_s": 1.0, "duration_s": 0.5}  # active at the ticks 1.0 to 1.4
IN_WINDOW = [t for t in TICKS if 1.0 <= t < 1.5]
DIRECTIONS = (TO_CONTROLLER, TO_HOST)
# a message each side sends: the host commands, the controller reports
MESSAGE = {TO_CONTROLLER: "CMD_LEFT", TO_HOST: "POS_LEFT"}


class Clock:
    """The cell's time, set by the test."""

    def __init__(self) -> None:
        self.time = 0.0

    def __call__(self) -> float:
        return self.time


def tagged(index: int, direction: str, name: str | None = None) -> can.Message:
    """A frame of message ``name`` (default: ``direction``'s) whose data is ``index``."""
    frame_id = PROTOCOL.frame_id(name or MESSAGE[direction])
    return can.Message(
        arbitration_id=frame_id, data=index.to_bytes(8, "little"), is_extended_id=False
    )


def index(message: can.Message) -> int:
    return int.from_bytes(message.data, "little")


def drain(recv) -> list[can.Message]:
    frames = []
    while (frame := recv(timeout=0)) is not None:
        frames.append(frame)
    return frames


class Link:
    """The host's bus behind the faults and the controller's bus, on one virtual channel."""

    def __init__(self, faults, seed: int = 0) -> None:
        channel = f"rtff-test-{uuid.uuid4().hex}"
        self.clock = Clock()
        self.controller = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        inner = can.Bus(interface="virtual", channel=channel)
        self.host = FaultyBus(inner, faults, self.clock, seed)

    def exchange(self, direction: str, message: can.Message | None = None) -> list[can.Message]:
        """Send ``message`` (if any) towards ``direction``; what arrives at the far end now."""
        if direction == TO_CONTROLLER:
            if message is not None:
                self.host.send(message)
            return drain(self.controller.recv)
        if message is not None:
            message.timestamp = self.clock.time
            self.controller.send(message)
        return drain(self.host.recv)

    def run(self, direction: str, make=tagged) -> tuple[list[can.Message], list[float]]:
        """One frame towards ``direction`` at each tick: what arrived, in order, and when."""
        arrived, times = [], []
        for i, tick in enumerate(TICKS):
            self.clock.time = tick
            frames = self.exchange(direction, make(i, direction))
            arrived += frames
            times += [tick] * len(frames)
        return arrived, times

    def close(self) -> None:
        self.host.shutdown()
        self.controller.shutdown()


@pytest.fixture
def link():
    links = []

    def make(faults, seed: int = 0) -> Link:
        links.append(Link(faults, seed))
        return links[-1]

    yield make
    for made in links:
        made.close()


def test_without_bus_faults_frames_pass_unchanged(link):
    cell = link([ControllerFault(), ControllerEstop()])  # the emulator's faults, not the bus's
    for direction in DIRECTIONS:
        arrived, times = cell.run(direction)
        assert [index(m) for m in arrived] == list(range(len(TICKS)))
        assert times == TICKS
    assert cell.host.state == can.BusState.ACTIVE
    assert cell.host.counts == {}


@pytest.mark.parametrize("direction", [TO_CONTROLLER, TO_HOST, "both"])
def test_frame_loss_drops_its_directions_frames_in_its_window_only(link, direction):
    cell = link([FrameLoss(**WINDOW, rate=1.0, direction=direction)])
    kept = [i for i, t in enumerate(TICKS) if t not in IN_WINDOW]
    for way in DIRECTIONS:
        arrived, _ = cell.run(way)
        lossy = direction in (way, "both")
        assert [index(m) for m in arrived] == (kept if lossy else list(range(len(TICKS))))
    lossy_ways = DIRECTIONS if direction == "both" else (direction,)
    assert cell.host.counts == {("frame_loss", way): len(IN_WINDOW) for way in lossy_ways}


def test_frame_loss_drops_its_rate_of_frames_and_the_seed_repeats_the_drops(link):
    frames, rate = 2000, 0.3

    def kept(seed: int) -> list[int]:
        cell = link([FrameLoss(rate=rate, direction=TO_HOST)], seed)
        for i in range(frames):
            cell.controller.send(tagged(i, TO_HOST))
        return [index(m) for m in drain(cell.host.recv)]

    first = kept(seed=1)
    dropped = frames - len(first)
    sigma = math.sqrt(frames * rate * (1 - rate))
    assert abs(dropped - frames * rate) < 4 * sigma
    assert first == sorted(first)  # the rest arrive in order
    assert kept(seed=1) == first
    assert kept(seed=2) != first


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_corruption_flips_one_bit_and_the_frame_then_fails_its_checksum(link, direction):
    cell = link([FrameCorruption(**WINDOW, direction=direction)])
    sent = [PROTOCOL.encode(MESSAGE[direction], {}, counter) for counter in range(len(TICKS))]
    originals = [bytes(data) for _, data in sent]

    def make(i, _):
        frame_id, data = sent[i]
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)

    arrived, _ = cell.run(direction, make)
    assert len(arrived) == len(TICKS)
    for tick, message, original in zip(TICKS, arrived, originals, strict=True):
        flipped = int.from_bytes(message.data, "little") ^ int.from_bytes(original, "little")
        if tick in IN_WINDOW:
            assert flipped.bit_count() == 1
            with pytest.raises(FrameError, match="checksum"):
                PROTOCOL.decode(message.arbitration_id, bytes(message.data))
        else:
            assert flipped == 0
            PROTOCOL.decode(message.arbitration_id, bytes(message.data))
    assert cell.host.counts == {("frame_corruption", direction): len(IN_WINDOW)}


def test_corruption_leaves_the_senders_frame_alone(link):
    cell = link([FrameCorruption(direction=TO_CONTROLLER)])
    frame = tagged(7, TO_CONTROLLER)
    (arrived,) = cell.exchange(TO_CONTROLLER, frame)
    assert index(frame) == 7 and index(arrived) != 7


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_delay_delivers_its_windows_frames_late_and_in_order(link, direction):
    cell = link([FrameDelay(**WINDOW, delay_s=0.3, direction=direction)])
    arrived, times = cell.run(direction)
    when = dict(zip((index(m) for m in arrived), times, strict=True))
    assert [index(m) for m in arrived] == list(range(len(TICKS)))  # a queue keeps its order
    last_late = IN_WINDOW[-1] + 0.3
    for i, tick in enumerate(TICKS):
        if tick in IN_WINDOW:
            assert when[i] == pytest.approx(tick + 0.3)
        elif tick > IN_WINDOW[-1] and tick < last_late:  # behind the late ones in the queue
            assert when[i] == pytest.approx(last_late)
        else:
            assert when[i] == pytest.approx(tick)
    assert cell.host.counts == {("frame_delay", direction): len(IN_WINDOW)}
    if direction == TO_HOST:  # a late frame is stamped late
        assert [m.timestamp for m in arrived] == pytest.approx(times)


def test_delay_at_a_rate_delays_some_frames_and_the_rest_queue_behind_them(link):
    cell = link([FrameDelay(rate=0.5, delay_s=10.0, direction=TO_HOST)])
    for i in range(200):
        cell.controller.send(tagged(i, TO_HOST))
    on_time = drain(cell.host.recv)  # those before the first delayed one
    cell.clock.time = 10.0
    late = drain(cell.host.recv)
    assert [index(m) for m in on_time + late] == list(range(200))
    assert 50 < cell.host.counts[("frame_delay", TO_HOST)] < 150
    assert len(on_time) < 20


def test_recv_sends_the_host_frames_that_fall_due(link):
    cell = link([FrameDelay(delay_s=0.1, direction=TO_CONTROLLER)])
    assert cell.exchange(TO_CONTROLLER, tagged(1, TO_CONTROLLER)) == []
    cell.clock.time = 0.1
    assert cell.host.recv(timeout=0) is None
    assert [index(m) for m in drain(cell.controller.recv)] == [1]


def test_recv_honours_its_timeout_while_a_frame_is_held_then_returns_it_when_due(link):
    cell = link([FrameDelay(delay_s=0.1, direction=TO_HOST)])
    cell.controller.send(tagged(1, TO_HOST))
    assert cell.host.recv(timeout=0.01) is None  # held: the cell's time has not moved
    result = []
    waiting = threading.Thread(target=lambda: result.append(cell.host.recv()), daemon=True)
    waiting.start()
    cell.clock.time = 0.1  # nothing more comes from the bus: only the due time wakes recv
    waiting.join(timeout=10)
    assert not waiting.is_alive()
    assert [index(m) for m in result] == [1]


def test_a_frame_arriving_while_late_ones_are_due_but_not_yet_taken_waits_behind_them(link):
    cell = link([FrameDelay(start_s=0.0, duration_s=0.1, delay_s=5.0, direction=TO_HOST)])
    cell.controller.send(tagged(1, TO_HOST))
    assert cell.host.recv(timeout=0.01) is None  # held until 5 s of the cell's time
    result = []
    waiting = threading.Thread(target=lambda: result.append(cell.host.recv()), daemon=True)
    waiting.start()  # it waits on the bus, the held frame not due yet
    time.sleep(0.2)
    cell.clock.time = 6.0  # the held frame falls due while the receiver is still waiting ...
    cell.controller.send(tagged(2, TO_HOST))  # ... and a frame after the window arrives
    waiting.join(timeout=10)
    assert [index(m) for m in result + drain(cell.host.recv)] == [1, 2]


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_reorder_swaps_a_frame_with_the_next_one(link, direction):
    cell = link([FrameReorder(**WINDOW, direction=direction)])
    arrived, _ = cell.run(direction)
    # 10, 12 and 14 are held back; 15 is after the window but still lets 14 out behind it
    swapped = [*range(10), 11, 10, 13, 12, 15, 14, *range(16, len(TICKS))]
    assert [index(m) for m in arrived] == swapped
    assert cell.host.counts == {("frame_reorder", direction): 3}
    if direction == TO_HOST:  # the held-back frame arrives with the one it follows
        assert [m.timestamp for m in arrived] == sorted(m.timestamp for m in arrived)


@pytest.mark.parametrize(
    ("direction", "heartbeat"), [(TO_CONTROLLER, "HOST_HEARTBEAT"), (TO_HOST, "CTRL_STATUS")]
)
def test_heartbeat_stop_drops_only_that_heartbeat_in_its_window(link, direction, heartbeat):
    cell = link([HeartbeatStop(**WINDOW, direction=direction)])
    names = ("HOST_HEARTBEAT", "CTRL_STATUS", "CMD_LEFT", "POS_LEFT")
    for way in DIRECTIONS:
        for tick in TICKS:
            cell.clock.time = tick
            arrived = []
            for i, name in enumerate(names):
                arrived += cell.exchange(way, tagged(i, way, name))
            stopped = way == direction and tick in IN_WINDOW
            expected = [n for n in names if not (stopped and n == heartbeat)]
            assert [names[index(m)] for m in arrived] == expected
    assert cell.host.counts == {("heartbeat_stop", direction): len(IN_WINDOW)}


def test_bus_off_refuses_sends_receives_nothing_and_reports_error(link):
    cell = link([BusOff(**WINDOW)])
    for tick in TICKS:
        cell.clock.time = tick
        if tick in IN_WINDOW:
            assert cell.host.state == can.BusState.ERROR
            with pytest.raises(can.CanOperationError, match="bus-off"):
                cell.host.send(tagged(0, TO_CONTROLLER))
            assert cell.controller.recv(timeout=0) is None
            cell.controller.send(tagged(1, TO_HOST))
            assert cell.host.recv(timeout=0.01) is None
        else:
            assert cell.host.state == can.BusState.ACTIVE
            assert len(cell.exchange(TO_CONTROLLER, tagged(0, TO_CONTROLLER))) == 1
            assert len(cell.exchange(TO_HOST, tagged(1, TO_HOST))) == 1  # none from the bus-off
    assert cell.host.counts == {
        ("bus_off", TO_CONTROLLER): len(IN_WINDOW),
        ("bus_off", TO_HOST): len(IN_WINDOW),
    }


def test_bus_off_loses_the_frames_other_faults_hold(link):
    cell = link([FrameDelay(delay_s=0.2), BusOff(start_s=0.1, duration_s=0.5)])
    cell.exchange(TO_CONTROLLER, tagged(1, TO_CONTROLLER))
    cell.exchange(TO_HOST, tagged(2, TO_HOST))
    cell.clock.time = 0.1
    assert cell.host.recv(timeout=0) is None
    cell.clock.time = 1.0
    assert cell.exchange(TO_CONTROLLER) == [] and cell.exchange(TO_HOST) == []
    assert cell.host.counts[("bus_off", TO_CONTROLLER)] == 1
    assert cell.host.counts[("bus_off", TO_HOST)] == 1


def test_error_passive_reports_passive_while_frames_flow(link):
    cell = link([ErrorPassive(**WINDOW)])
    for tick in TICKS:
        cell.clock.time = tick
        passive = tick in IN_WINDOW
        assert cell.host.state == (can.BusState.PASSIVE if passive else can.BusState.ACTIVE)
        assert len(cell.exchange(TO_CONTROLLER, tagged(0, TO_CONTROLLER))) == 1
        assert len(cell.exchange(TO_HOST, tagged(1, TO_HOST))) == 1
    assert cell.host.counts == {}


def test_recv_in_one_thread_does_not_block_send_in_another(link):
    cell = link([FrameLoss(start_s=100.0)])  # faults configured, none active: the locked path
    frames, received = 500, []

    def receive():
        while len(received) < frames:
            received.append(cell.host.recv())  # blocks in the bus while the sender sends

    def send():
        for i in range(frames):
            cell.host.send(tagged(i, TO_CONTROLLER))

    receiver = threading.Thread(target=receive, daemon=True)
    sender = threading.Thread(target=send, daemon=True)
    receiver.start()
    sender.start()
    sender.join(timeout=10)
    for i in range(frames):
        cell.controller.send(tagged(i, TO_HOST))
    receiver.join(timeout=10)
    assert not sender.is_alive() and not receiver.is_alive()
    assert [index(m) for m in received] == list(range(frames))
    assert [index(m) for m in drain(cell.controller.recv)] == list(range(frames))


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        (lambda: FrameLoss(rate=0.0), r"rate must be in \(0, 1\]"),
        (lambda: FrameLoss(rate=1.5), r"rate must be in \(0, 1\]"),
        (lambda: FrameReorder(rate=float("nan")), r"rate must be in \(0, 1\]"),
        (
            lambda: FrameCorruption(direction="sideways"),
            "direction must be one of both, to_controller, to_host",
        ),
        (
            lambda: HeartbeatStop(direction="both"),
            "direction must be one of to_controller, to_host",
        ),
        (lambda: FrameDelay(delay_s=0.0), "delay_s must be finite and > 0"),
        (lambda: FrameDelay(delay_s=-0.1), "delay_s must be finite and > 0"),
        (lambda: ControllerFault(code=0), r"code must be an integer in 1\.\.255"),
        (lambda: ControllerFault(code=256), r"code must be an integer in 1\.\.255"),
        (lambda: BusOff(start_s=-1.0), "start_s must be finite and >= 0"),
    ],
)
def test_bad_faults_are_refused_with_the_field_and_the_constraint(fault, message):
    with pytest.raises(ValueError, match=message):
        fault()


def test_draccus_parses_a_list_of_bus_faults():
    faults = draccus.decode(
        list[BusFaultConfig],
        [
            {"type": "frame_loss", "start_s": 1.0, "duration_s": 0.5, "rate": 0.2},
            {"type": "frame_delay", "delay_s": 0.05, "direction": "to_host"},
            {"type": "heartbeat_stop", "direction": "to_host"},
            {"type": "controller_fault", "code": 4},
        ],
    )
    assert faults == [
        FrameLoss(start_s=1.0, duration_s=0.5, rate=0.2),
        FrameDelay(delay_s=0.05, direction=TO_HOST),
        HeartbeatStop(direction=TO_HOST),
        ControllerFault(code=4),
    ]
    with pytest.raises(draccus.utils.ParsingError):
        draccus.decode(BusFaultConfig, {"type": "frame_loss", "rate": 0})


def test_the_defaults_are_valid_and_round_trip_through_draccus():
    for kind in BusFaultConfig.get_known_choices():
        fault = BusFaultConfig.get_choice_class(kind)()
        assert draccus.decode(BusFaultConfig, draccus.encode(fault)) == fault
