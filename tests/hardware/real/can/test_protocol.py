import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.interfaces import ARM_SIDES, ArmState
from hardware.real.can.protocol import (
    STATE_PARTS,
    AliveCounter,
    ArmStateAssembler,
    ControllerState,
    FaultCode,
    FrameError,
    HostState,
    Mode,
    command_signals,
    crc8,
    fault_name,
    frame_checksum,
    shipped_protocol,
    side_suffix,
    state_signals,
)

PROTOCOL = shipped_protocol()
MESSAGES = PROTOCOL.database.messages
E2E_SIGNALS = ("Counter", "Checksum")


def payload(message):
    return [signal for signal in message.signals if signal.name not in E2E_SIGNALS]


SIGNALS = [
    pytest.param(message, signal, id=f"{message.name}.{signal.name}")
    for message in MESSAGES
    for signal in payload(message)
]
PER_MESSAGE = [pytest.param(message, id=message.name) for message in MESSAGES]


def reference_crc8(data):
    """CRC-8 SAE J1850 bit by bit: polynomial 0x1D, initial 0xFF, final XOR 0xFF, MSB first."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def half_step(message_name, signal_name):
    signal = PROTOCOL.database.get_message_by_name(message_name).get_signal_by_name(signal_name)
    return signal.scale / 2 * (1 + 1e-9)


def round_trip(message_name, signals, counter=0):
    frame_id, data = PROTOCOL.encode(message_name, signals, counter)
    return PROTOCOL.decode(frame_id, data)


def some_frame(message):
    """A frame of ``message`` with every payload signal at a non-zero value."""
    signals = {s.name: s.minimum + (s.maximum - s.minimum) / 3 for s in payload(message)}
    return PROTOCOL.encode(message.name, signals, counter=5)


@pytest.mark.parametrize("message", PER_MESSAGE)
def test_every_message_carries_the_e2e_signals_where_the_protocol_expects_them(message):
    assert message.length == 8
    assert not message.is_extended_frame
    counter = message.get_signal_by_name("Counter")
    checksum = message.get_signal_by_name("Checksum")
    assert (counter.start, counter.length, counter.byte_order) == (52, 4, "little_endian")
    assert (checksum.start, checksum.length, checksum.byte_order) == (56, 8, "little_endian")
    assert all(signal.byte_order == "little_endian" for signal in message.signals)


@pytest.mark.parametrize(("message", "signal"), SIGNALS)
def test_every_signal_round_trips_at_its_limits_zero_and_middle(message, signal):
    low, high = signal.minimum, signal.maximum
    assert PROTOCOL.signal_range(message.name, signal.name) == (low, high)
    values = [low, high, (low + high) / 2] + ([0.0] if low <= 0.0 <= high else [])
    for value in values:
        frame = round_trip(message.name, {signal.name: value})
        assert frame.name == message.name
        assert abs(frame.signals[signal.name] - value) <= half_step(message.name, signal.name)
        others = {name: decoded for name, decoded in frame.signals.items() if name != signal.name}
        assert others == {s.name: 0 for s in payload(message) if s.name != signal.name}


@pytest.mark.parametrize(("message", "signal"), SIGNALS)
def test_values_beyond_a_signal_range_saturate_to_its_bounds(message, signal):
    low, high = signal.minimum, signal.maximum
    span = high - low
    tolerance = half_step(message.name, signal.name)
    for beyond, bound in ((high + span, high), (low - span, low), (1e12, high), (-1e12, low)):
        decoded = round_trip(message.name, {signal.name: beyond}).signals[signal.name]
        assert abs(decoded - bound) <= tolerance


@pytest.mark.parametrize(("message", "signal"), SIGNALS)
def test_nan_encodes_as_zero(message, signal):
    assert round_trip(message.name, {signal.name: math.nan}).signals[signal.name] == 0


def in_range_values(message):
    return st.fixed_dictionaries(
        {signal.name: st.floats(signal.minimum, signal.maximum) for signal in payload(message)}
    )


messages_and_values = st.sampled_from(MESSAGES).flatmap(
    lambda message: st.tuples(st.just(message), in_range_values(message))
)


@settings(max_examples=300, derandomize=True, deadline=None)
@given(message_and_values=messages_and_values, counter=st.integers(-1000, 1000))
def test_all_signals_of_a_message_round_trip_together(message_and_values, counter):
    message, values = message_and_values
    frame = round_trip(message.name, values, counter)
    assert frame.counter == counter % 16
    assert set(frame.signals) == set(values)
    for name, value in values.items():
        assert abs(frame.signals[name] - value) <= half_step(message.name, name)


def test_encoding_refuses_an_unknown_message_or_signal():
    with pytest.raises(KeyError, match="no message 'CMD_MIDDLE'"):
        PROTOCOL.encode("CMD_MIDDLE", {}, 0)
    with pytest.raises(KeyError, match="has no signal"):
        PROTOCOL.encode("CMD_LEFT", {"Vz": 0.1}, 0)


@pytest.mark.parametrize(
    ("data", "check"),
    [
        (b"123456789", 0x4B),  # the catalogued check value of CRC-8/SAE-J1850
        # The AUTOSAR CRC library's examples for its SAE J1850 CRC-8:
        (bytes.fromhex("00000000"), 0x59),
        (bytes.fromhex("F20183"), 0x37),
        (bytes.fromhex("0FAA0055"), 0x79),
        (bytes.fromhex("00FF5511"), 0xB8),
        (bytes.fromhex("332255AABBCCDDEEFF"), 0xCB),
        (bytes.fromhex("926B55"), 0x8C),
        (bytes.fromhex("FFFFFFFF"), 0x74),
    ],
)
def test_crc8_matches_the_sae_j1850_check_values(data, check):
    assert reference_crc8(data) == check
    assert crc8(data) == check


@settings(max_examples=200, derandomize=True, deadline=None)
@given(data=st.binary(max_size=16))
def test_crc8_matches_a_bitwise_reference(data):
    assert crc8(data) == reference_crc8(data)


@settings(max_examples=200, derandomize=True, deadline=None)
@given(message_and_values=messages_and_values, counter=st.integers(0, 15))
def test_the_checksum_covers_the_identifier_and_data_bytes_0_to_6(message_and_values, counter):
    message, values = message_and_values
    frame_id, data = PROTOCOL.encode(message.name, values, counter)
    assert frame_id == message.frame_id
    assert data[6] >> 4 == counter
    assert data[7] == reference_crc8(frame_id.to_bytes(2, "little") + data[:7])
    assert frame_checksum(frame_id, data) == data[7]


@pytest.mark.parametrize("message", PER_MESSAGE)
def test_a_single_flipped_bit_is_refused(message):
    frame_id, data = some_frame(message)
    for bit in range(64):
        corrupted = bytearray(data)
        corrupted[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(FrameError, match="wrong checksum"):
            PROTOCOL.decode(frame_id, bytes(corrupted))


def test_a_frame_under_another_message_identifier_is_refused():
    # The CRC is affine in its input, so whether two identifiers' checksums differ does not depend
    # on the data: one frame per pair covers every frame.
    for sent, received in itertools.permutations(MESSAGES, 2):
        _, data = some_frame(sent)
        with pytest.raises(FrameError, match="wrong checksum"):
            PROTOCOL.decode(received.frame_id, data)


@pytest.mark.parametrize("message", PER_MESSAGE)
def test_a_frame_of_the_wrong_length_is_refused(message):
    frame_id, data = some_frame(message)
    for wrong in (b"", data[:7], data + b"\x00"):
        with pytest.raises(FrameError, match=f"{len(wrong)} data bytes, expected 8"):
            PROTOCOL.decode(frame_id, wrong)


@pytest.mark.parametrize("frame_id", [0x000, 0x003, 0x102, 0x7FF])
def test_an_unknown_identifier_is_refused(frame_id):
    _, data = some_frame(MESSAGES[0])
    with pytest.raises(FrameError, match=f"unknown frame identifier 0x{frame_id:03X}"):
        PROTOCOL.decode(frame_id, data)


@pytest.mark.parametrize(("counter", "sent"), [(0, 0), (15, 15), (16, 0), (17, 1), (-1, 15)])
def test_counters_wrap_modulo_16(counter, sent):
    assert round_trip("HOST_HEARTBEAT", {}, counter).counter == sent


@pytest.mark.parametrize("last", range(16))
def test_alive_counter_accepts_steps_1_to_8_and_refuses_repeats_and_older_frames(last):
    for step in range(16):
        alive = AliveCounter()
        assert alive.accept(last)
        counter = (last + step) % 16
        new = 1 <= step <= 8
        assert alive.accept(counter) is new
        assert alive.last == (counter if new else last)
        assert alive.lost == (step - 1 if new else 0)


@pytest.mark.parametrize("counter", range(16))
def test_after_a_gap_longer_than_eight_cycles_any_counter_starts_the_count_again(counter):
    alive = AliveCounter(cycle_s=0.004)
    assert alive.accept(5, received_s=1.0)
    assert alive.accept(counter, received_s=1.040)  # 10 cycles later: it may have wrapped
    assert alive.last == counter and alive.lost == 9
    repeated = alive.accept(counter, received_s=1.044)
    assert not repeated  # within the window the counter is judged again


def test_within_eight_cycles_the_counter_is_judged_even_with_times():
    alive = AliveCounter(cycle_s=0.004)
    assert alive.accept(5, received_s=1.0)
    assert not alive.accept(4, received_s=1.032)  # 8 cycles: an older frame, refused
    assert alive.accept(13, received_s=1.032) and alive.lost == 7


def test_alive_counter_counts_lost_frames_across_the_wrap():
    alive = AliveCounter()
    accepted = [alive.accept(counter) for counter in (14, 15, 0, 3, 3, 2, 4, 12, 11)]
    assert accepted == [True, True, True, True, False, False, True, True, False]
    assert alive.last == 12
    assert alive.lost == 2 + 7


PARTS = {
    "POS": {"X": 0.1, "Y": -0.2, "Z": 0.03},
    "ROT": {"Roll": 0.01, "Pitch": -0.02, "Yaw": 1.5},
    "FORCE": {"Fx": 0.5, "Fy": -0.25, "Fz": 4.0},
    "TORQUE": {"Tx": 0.001, "Ty": 0.002, "Tz": -0.003},
}


def test_assembler_waits_for_every_part_then_joins_them_at_the_oldest_time():
    assembler = ArmStateAssembler()
    for part, received_s in zip(STATE_PARTS, (2.0, 1.5, 3.0, 2.5), strict=True):
        assert assembler.state() is None
        assert assembler.oldest_part_s() is None
        assembler.offer(part, PARTS[part], received_s)
    state = assembler.state()
    np.testing.assert_array_equal(state.position, [0.1, -0.2, 0.03])
    np.testing.assert_array_equal(state.orientation, [0.01, -0.02, 1.5])
    np.testing.assert_array_equal(state.force, [0.5, -0.25, 4.0])
    np.testing.assert_array_equal(state.torque, [0.001, 0.002, -0.003])
    assert state.timestamp == assembler.oldest_part_s() == 1.5
    assembler.offer("ROT", {"Roll": 0.0, "Pitch": 0.0, "Yaw": -1.0}, 4.0)
    state = assembler.state()
    assert state.yaw == -1.0
    assert state.timestamp == 2.0


vectors = {
    "position": (-1.6, 1.6),
    "orientation": (-math.pi, math.pi),
    "force": (-65.0, 65.0),
    "torque": (-3.2, 3.2),
}
arm_states = st.builds(
    ArmState,
    **{
        name: st.tuples(*[st.floats(low, high)] * 3).map(np.array)
        for name, (low, high) in vectors.items()
    },
)
FIRST_SIGNAL = {"position": "X", "orientation": "Roll", "force": "Fx", "torque": "Tx"}
PART_OF = {"position": "POS", "orientation": "ROT", "force": "FORCE", "torque": "TORQUE"}


@settings(max_examples=100, derandomize=True, deadline=None)
@given(
    state=arm_states,
    side=st.sampled_from(ARM_SIDES),
    echo=st.integers(0, 1000),
    mode=st.sampled_from(Mode),
    received_s=st.floats(0.0, 1e4),
)
def test_an_arm_state_round_trips_through_its_four_frames(state, side, echo, mode, received_s):
    suffix = side_suffix(side)
    assembler = ArmStateAssembler()
    for offset, (part, signals) in enumerate(state_signals(state, echo, mode).items()):
        frame = round_trip(f"{part}_{suffix}", signals, counter=offset)
        assert frame.name == f"{part}_{suffix}"
        assembler.offer(part, frame.signals, received_s + offset * 1e-4)
        if part == "POS":
            assert frame.signals["CmdEcho"] == echo % 16
        if part == "ROT":
            assert frame.signals["ModeApplied"] == mode
    decoded = assembler.state()
    assert decoded.timestamp == received_s
    for name, signal in FIRST_SIGNAL.items():
        tolerance = half_step(f"{PART_OF[name]}_{suffix}", signal)
        np.testing.assert_allclose(getattr(decoded, name), getattr(state, name), atol=tolerance)


@settings(max_examples=100, derandomize=True, deadline=None)
@given(
    twist=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-2.0, 2.0)),
    force=st.floats(0.0, 25.0),
    mode=st.sampled_from(Mode),
    side=st.sampled_from(ARM_SIDES),
)
def test_command_signals_send_the_force_only_when_pressing(twist, force, mode, side):
    signals = command_signals(np.array(twist), force, mode)
    assert signals["ForceZ"] == (force if mode == Mode.PRESS else 0.0)
    name = f"CMD_{side_suffix(side)}"
    frame = round_trip(name, signals)
    assert frame.signals["Mode"] == mode
    for signal, value in zip(
        ("Vx", "Vy", "Wz", "ForceZ"), (*twist, signals["ForceZ"]), strict=True
    ):
        assert abs(frame.signals[signal] - value) <= half_step(name, signal)


@pytest.mark.parametrize(
    ("enum", "message", "signal"),
    [
        (Mode, "CMD_LEFT", "Mode"),
        (Mode, "ROT_RIGHT", "ModeApplied"),
        (Mode, "CTRL_STATUS", "LeftMode"),
        (HostState, "HOST_HEARTBEAT", "HostState"),
        (ControllerState, "CTRL_STATUS", "CtrlState"),
        (FaultCode, "CTRL_STATUS", "FaultCode"),
    ],
)
def test_the_enums_name_the_dbc_values(enum, message, signal):
    choices = PROTOCOL.database.get_message_by_name(message).get_signal_by_name(signal).choices
    named = {value: str(name) for value, name in choices.items() if str(name) != "RESERVED"}
    assert named == {member.value: member.name for member in enum}


def test_fault_names():
    assert fault_name(4) == "FORCE_LIMIT"
    assert fault_name(200) == "UNKNOWN_200"


def test_side_suffix():
    assert [side_suffix(side) for side in ARM_SIDES] == ["LEFT", "RIGHT"]
    with pytest.raises(ValueError, match="arm side"):
        side_suffix("middle")
