import io
import os

import pytest

from hardware.teleop.device import (
    PadInput,
    TeleopDeviceConfig,
    TeleopDeviceError,
    TeleopEvent,
    TeleopReading,
)
from hardware.teleop.keyboard import KeyboardConfig, KeyboardTeleop
from hardware.teleop.keymap import LAYOUT, MOTION_KEYS
from hardware.teleop.keys import (
    REPEAT_S,
    KeyPress,
    ScriptedKeys,
    TerminalKeys,
    key_names,
    parse_key_script,
    read_key_script,
)


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def keyboard(script: str, **config) -> tuple[KeyboardTeleop, FakeClock]:
    clock = FakeClock()
    device = KeyboardTeleop(
        KeyboardConfig(**config), ScriptedKeys(parse_key_script(script), clock), clock
    )
    device.connect()
    return device, clock


def readings(device: KeyboardTeleop, clock: FakeClock, seconds: float, period: float = 0.05):
    out = []
    for _ in range(round(seconds / period)):
        out.append(device.read())
        clock.now += period
    return out


def test_both_kinds_of_device_register_themselves():
    import hardware.real.spacemouse.device  # noqa: F401

    assert {"keyboard", "spacemouse"} <= set(TeleopDeviceConfig.get_known_choices())


def test_terminal_bytes_become_key_names():
    assert key_names("wA\t \n\r\x7f\x08") == [
        "w",
        "A",
        "tab",
        "space",
        "enter",
        "enter",
        "backspace",
        "backspace",
    ]
    assert key_names("\x1b") == ["esc"]
    assert key_names("\x1b[A\x1bOPq\x1b[15~w\x03") == ["q", "w"]  # arrows, F-keys, ctrl-c dropped


def test_a_key_script_repeats_held_keys_as_a_terminal_does():
    presses = parse_key_script("# a comment\n0.5 tab\n0.0 W 0.1  # held\n\n1 esc\n")
    assert presses[0] == KeyPress(0.0, "W")
    held = [p for p in presses if p.key == "W"]
    assert len(held) == int(0.1 / REPEAT_S) + 1 and held[-1].time_s <= 0.1 + 1e-9
    assert [p.key for p in presses[-2:]] == ["tab", "esc"]


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("0.1", r"line 1: expected TIME KEY \[HOLD\]"),
        ("soon w", "line 1: TIME and HOLD must be numbers"),
        ("-1 w", "line 1: TIME and HOLD must be finite and >= 0"),
        ("0 f5", "line 1: unknown key 'f5'"),
    ],
)
def test_a_bad_key_script_is_refused_naming_its_line(line, message):
    with pytest.raises(ValueError, match=message):
        parse_key_script(line)


def test_a_missing_key_script_says_so(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_key_script(tmp_path / "none.keys")


def test_scripted_keys_start_at_the_first_read_and_come_once():
    clock = FakeClock()
    source = ScriptedKeys(parse_key_script("0 a\n0.2 b\n0.2 c"), clock)
    assert source.pressed() == []  # not connected
    source.connect()
    clock.now += 5.0  # time before the first read does not count
    assert source.pressed() == ["a"]
    clock.now += 0.1
    assert source.pressed() == [] and not source.finished
    clock.now += 0.1
    assert source.pressed() == ["b", "c"] and source.finished


def test_the_deadman_toggles_both_pads():
    device, clock = keyboard("0 d 0.3\n0.5 tab\n0.5 d 0.3\n1.0 tab")
    before = readings(device, clock, 0.45)
    assert not any(r.left.enabled or r.right.enabled for r in before)
    assert before[0].left.twist == (0.5, 0.0, 0.0)  # seen, but the mapping must not move it
    clock.now = 100.5
    after = readings(device, clock, 0.3)
    assert all(r.left.enabled and r.right.enabled for r in after)
    assert all(r.left.twist == (0.5, 0.0, 0.0) for r in after)
    assert all(r.right.twist == (0.0, 0.0, 0.0) for r in after)
    clock.now = 101.0
    off = device.read()
    assert not off.left.enabled and off.left.twist == (0.0, 0.0, 0.0)  # held keys forgotten


def test_a_held_key_moves_while_it_repeats_and_stops_key_hold_s_after():
    device, clock = keyboard("0 tab\n0 i 0.5", key_hold_s=0.2)
    moving = readings(device, clock, 0.5)
    assert all(r.right.twist == (0.0, 0.5, 0.0) for r in moving)
    tail = readings(device, clock, 0.4)
    times = [k * 0.05 for k in range(len(tail))]
    for t, reading in zip(times, tail, strict=True):
        if t > 0.2 + 0.05:
            assert reading.right.twist == (0.0, 0.0, 0.0)
    assert tail[-1].right.enabled  # still enabled, only stopped


def test_every_motion_key_moves_its_pad_along_its_axis_and_shift_moves_at_full_speed():
    for key, (side, axis, sign) in MOTION_KEYS.items():
        for typed, deflection in ((key, 0.5), (key.upper(), 1.0)):
            device, clock = keyboard(f"0 tab\n0 {typed}")
            pad = device.read().pad(side)
            expected = [0.0, 0.0, 0.0]
            expected[axis] = sign * deflection
            assert pad.twist == tuple(expected), typed
            other = device.read().pad("right" if side == "left" else "left")
            assert other.twist == (0.0, 0.0, 0.0)


def test_press_toggles_at_the_force_level_and_force_keys_step_it():
    device, clock = keyboard("0 z\n0.1 c\n0.1 c\n0.2 m\n0.2 ,\n0.3 z", force_level=0.4)
    first = device.read()
    assert first.left.press == 0.4 and first.right.press == 0.0
    clock.now += 0.1
    assert device.read().left.press == pytest.approx(0.6)
    clock.now += 0.1
    both = device.read()
    assert both.right.press == pytest.approx(0.3) and both.left.press == pytest.approx(0.6)
    clock.now += 0.1
    assert device.read().left.press == 0.0  # toggled off: lift
    device, clock = keyboard("0 z\n" + "\n".join("0 x" for _ in range(20)), force_step=0.1)
    assert device.read().left.press == pytest.approx(0.1)  # never below one step while pressing


def test_space_stops_everything_and_the_event_keys_raise_their_events():
    device, clock = keyboard("0 tab\n0 w 1\n0.2 space\n0.3 enter\n0.3 backspace\n0.4 r\n0.5 esc")
    assert device.read().left.twist == (0.0, 0.5, 0.0)
    clock.now += 0.2
    stopped = device.read()
    assert stopped.events == {TeleopEvent.STOP}
    assert not stopped.left.enabled and stopped.left.twist == (0.0, 0.0, 0.0)
    clock.now += 0.1
    assert device.read().events == {TeleopEvent.SUCCESS, TeleopEvent.FAILURE}
    clock.now += 0.1
    assert device.read().events == {TeleopEvent.REWRINKLE}
    clock.now += 0.1
    assert device.read().events == {TeleopEvent.QUIT}
    assert device.read().events == frozenset()


def test_the_keyboard_reads_discrete_values_and_describes_its_layout():
    device, _ = keyboard("0 tab")
    assert device.read().analog is False
    assert device.describe() == LAYOUT
    assert "tab" in LAYOUT and "esc" in LAYOUT and "re-wrinkle" in LAYOUT


def test_the_config_builds_a_scripted_or_a_terminal_device(tmp_path):
    script = tmp_path / "s.keys"
    script.write_text("0 tab\n")
    clock = FakeClock()
    scripted = KeyboardConfig(script=script).build(clock)
    with scripted:
        assert scripted.read().left.enabled
    assert not scripted.is_connected()
    assert isinstance(KeyboardConfig().build().source, TerminalKeys)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"key_hold_s": 0}, "key_hold_s must be finite and > 0"),
        ({"speed": 1.5}, r"speed must lie in \(0, 1\]"),
        ({"force_step": 0}, r"force_step must lie in \(0, 1\]"),
    ],
)
def test_bad_keyboard_settings_are_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        KeyboardConfig(**changes)


def test_a_terminal_is_put_in_cbreak_mode_and_restored():
    import termios

    master, slave = os.openpty()
    stream = os.fdopen(slave, "r")
    try:
        before = termios.tcgetattr(slave)
        source = TerminalKeys(stream)
        with source:
            assert termios.tcgetattr(slave)[3] & termios.ICANON == 0
            os.write(master, b"w\t\x1b")
            assert source.pressed() == ["w", "tab", "esc"]
            assert source.pressed() == []  # never waits
        assert termios.tcgetattr(slave) == before and not source.is_connected()
    finally:
        stream.close()
        os.close(master)


def test_a_keyboard_without_a_terminal_is_one_line_error():
    with pytest.raises(TeleopDeviceError, match="not one; run it in a terminal"):
        TerminalKeys(io.StringIO()).connect()


def test_a_faulty_reading_enables_no_pad():
    pad = PadInput((0.5, 0.0, 0.0), 0.4, True)
    reading = TeleopReading(pad, pad, fault="lost")
    assert not reading.left.enabled and not reading.right.enabled
    assert reading.left.twist == pad.twist
    with pytest.raises(ValueError, match="twist must be finite and within"):
        PadInput((2.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="press must be finite and within"):
        PadInput(press=float("nan"))
