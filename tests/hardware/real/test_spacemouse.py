"""The SpaceMouse driver against a fake of hidapi's ``hid`` module (the vendor boundary)."""

import struct
import sys

import numpy as np
import pytest

from control.teleop import TeleopMapping, TeleopMappingConfig
from hardware.real.spacemouse.device import (
    INSTALL_HINT,
    SpaceMouseConfig,
    SpaceMousePair,
    list_spacemice,
)
from hardware.teleop.device import TeleopDeviceError, TeleopEvent
from hardware.teleop.keys import ScriptedKeys, parse_key_script


def translation(x, y, z):
    return [1, *struct.pack("<3h", x, y, z)]


def rotation(rx, ry, rz):
    return [2, *struct.pack("<3h", rx, ry, rz)]


def six_axes(*counts):
    return [1, *struct.pack("<6h", *counts)]


def buttons(mask):
    return [3, mask, 0]


class FakeHidDevice:
    """Replays scripted reports: each ``read`` gives the next report of the current batch."""

    def __init__(self, hid, fail_open=None):
        self.hid = hid
        self.fail_open = fail_open
        self.path = None
        self.batches = []
        self.nonblocking = None
        self.closed = False

    def open_path(self, path):
        if self.fail_open is not None:
            raise self.fail_open
        self.path = path
        self.batches = [list(batch) for batch in self.hid.streams[path]]
        self.hid.opened.append(self)

    def set_nonblocking(self, value):
        self.nonblocking = value

    def read(self, size):
        if self.hid.lost == self.path:
            raise OSError("read error")
        if not self.batches or not self.batches[0]:
            if self.batches:
                self.batches.pop(0)
            return []
        return list(self.batches[0].pop(0))[:size]

    def close(self):
        self.closed = True


class FakeHid:
    """The ``hid`` module: ``enumerate`` and ``device``."""

    def __init__(self, infos, streams=None, fail_open=None):
        self.infos = infos
        self.streams = streams or {info["path"]: [] for info in infos}
        self.fail_open = fail_open
        self.opened = []
        self.lost = None

    def enumerate(self, vendor_id=0, product_id=0):
        return list(self.infos)

    def device(self):
        return FakeHidDevice(self, self.fail_open)


def info(path, serial, vendor=0x256F, product=0xC635, usage_page=1, usage=8):
    return {
        "path": path,
        "serial_number": serial,
        "product_string": "SpaceMouse Compact",
        "manufacturer_string": "3Dconnexion",
        "vendor_id": vendor,
        "product_id": product,
        "usage_page": usage_page,
        "usage": usage,
        "interface_number": 0,
    }


LEFT = info(b"/dev/hidraw1", "L123")
RIGHT = info(b"/dev/hidraw2", "R456")


def pair(hid, **config):
    device = SpaceMousePair(SpaceMouseConfig(event_keys=False, **config), hid=hid)
    device.connect()
    return device


def test_only_spacemice_are_listed_in_the_order_of_their_paths():
    keyboard = info(b"/dev/hidraw0", "", vendor=0x046D, product=0xC31C)  # a Logitech keyboard
    receiver_extra = info(b"/dev/hidraw3", "", usage_page=0xFF00, usage=1)
    navigator = info(b"/dev/hidraw4", "", vendor=0x046D, product=0xC626)
    hid = FakeHid([RIGHT, keyboard, receiver_extra, LEFT, navigator])
    assert [d.path for d in list_spacemice(hid)] == [
        b"/dev/hidraw1",
        b"/dev/hidraw2",
        b"/dev/hidraw4",
    ]


def test_the_first_device_is_the_left_pad_unless_the_config_names_them():
    hid = FakeHid([RIGHT, LEFT])
    device = pair(hid)
    assert [d.serial for d in device.devices] == ["L123", "R456"]
    assert all(d.nonblocking == 1 for d in hid.opened)
    swapped = pair(FakeHid([RIGHT, LEFT]), left="R456", right="/dev/hidraw1")
    assert [d.serial for d in swapped.devices] == ["R456", "L123"]
    device.disconnect()
    assert all(d.closed for d in hid.opened) and not device.is_connected()


def test_scripted_reports_become_normalised_pad_inputs():
    streams = {
        LEFT["path"]: [[translation(175, -350, 0), rotation(0, 0, -175), buttons(0b01)]],
        RIGHT["path"]: [[six_axes(0, 0, 350, 0, 0, 0), buttons(0b10)]],
    }
    device = pair(FakeHid([LEFT, RIGHT], streams))
    reading = device.read()
    assert reading.analog and not reading.fault
    # x as reported; y, z and yaw flipped into Σw's convention (HID: y to the operator, z down)
    assert reading.left.twist == pytest.approx((0.5, 1.0, 0.5))
    assert reading.left.enabled and reading.left.press == 0.0
    assert reading.right.press == pytest.approx(1.0)  # the cap pushed fully down
    assert not reading.right.enabled  # the right button is not the deadman
    assert device.read().left.twist == pytest.approx((0.5, 1.0, 0.5))  # no report: it stands


def test_every_report_waiting_is_taken_and_the_newest_kept():
    streams = {
        LEFT["path"]: [[translation(100, 0, 0), translation(700, 0, 0), buttons(1)], []],
        RIGHT["path"]: [[], []],
    }
    device = pair(FakeHid([LEFT, RIGHT], streams))
    assert device.read().left.twist[0] == 1.0  # clipped at full scale
    assert device.read().left.twist[0] == 1.0


def test_the_fake_stream_maps_to_twists_and_forces_with_dead_zone_limits_and_deadman():
    stream = [
        [translation(20, 0, 0), buttons(1)],  # inside the dead zone: no motion
        [translation(350, 0, 0)],  # full deflection: the speed limit
        [translation(350, 0, 175)],  # the cap half pushed down: half-way up the press range
        [buttons(0)],  # deadman let go: stop, hold the force
    ]
    streams = {LEFT["path"]: stream, RIGHT["path"]: [[] for _ in stream]}
    device = pair(FakeHid([LEFT, RIGHT], streams))
    config = TeleopMappingConfig(max_linear_speed=0.08, max_force_n=10.0, dead_zone=0.1)
    mapping = TeleopMapping(config)
    commands = [mapping.command(device.read()) for _ in stream]
    assert commands[0].left.vx == 0.0 and commands[0].left.fz == 0.0
    assert commands[1].left.vx == pytest.approx(0.08) and commands[1].left.vy == 0.0
    press = (0.5 - 0.1) / 0.9
    assert commands[2].left.fz == pytest.approx(10.0 * press)
    assert (commands[3].left.vx, commands[3].left.vy, commands[3].left.wz) == (0.0, 0.0, 0.0)
    assert commands[3].left.fz == pytest.approx(10.0 * press)
    assert all(c.right.as_vector().tolist() == [0.0] * 4 for c in commands)


def test_events_come_from_the_event_keys():
    clock = lambda: 0.0  # noqa: E731
    keys = ScriptedKeys(parse_key_script("0 enter\n0 r\n0 w"), clock)
    device = SpaceMousePair(SpaceMouseConfig(), events=keys, hid=FakeHid([LEFT, RIGHT]))
    with device:
        assert device.read().events == {TeleopEvent.SUCCESS, TeleopEvent.REWRINKLE}
    assert not keys.is_connected()


def test_a_lost_device_is_a_fault_that_enables_no_pad():
    streams = {LEFT["path"]: [[buttons(1)]], RIGHT["path"]: [[]]}
    hid = FakeHid([LEFT, RIGHT], streams)
    device = pair(hid)
    assert device.read().left.enabled
    hid.lost = LEFT["path"]
    reading = device.read()
    assert "a SpaceMouse was lost" in reading.fault and not reading.left.enabled
    assert TeleopMapping().command(reading).left.as_vector().tolist() == [0.0] * 4


def test_without_hidapi_the_error_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "hid", None)
    with pytest.raises(TeleopDeviceError) as error:
        SpaceMousePair(SpaceMouseConfig()).connect()
    assert INSTALL_HINT in str(error.value) and "\n" not in str(error.value)


def test_fewer_than_two_devices_are_listed_in_one_line():
    with pytest.raises(TeleopDeviceError) as error:
        pair(FakeHid([LEFT]))
    message = str(error.value)
    assert "needs two SpaceMice, found 1" in message and "/dev/hidraw1" in message
    assert "\n" not in message
    with pytest.raises(TeleopDeviceError, match="found 0: none"):
        pair(FakeHid([]))


def test_a_named_device_that_is_not_there_is_refused():
    with pytest.raises(TeleopDeviceError, match="teleop.device.left: no SpaceMouse .* 'X9'"):
        pair(FakeHid([LEFT, RIGHT]), left="X9")


def test_permission_denied_gives_the_udev_rule():
    unreadable = [info(b"/dev/rtff-test-hidraw1", "A"), info(b"/dev/rtff-test-hidraw2", "B")]
    hid = FakeHid(unreadable, fail_open=OSError("open failed"))
    with pytest.raises(TeleopDeviceError) as error:
        pair(hid)
    message = str(error.value)
    assert "permission denied" in message and "256f" in message and "046d" in message
    assert "udevadm" in message and "\n" not in message


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"full_scale": 0}, "full_scale must be finite and > 0"),
        ({"axis_signs": (1, 1, 1)}, "axis_signs must be six values"),
        ({"left": "A", "right": "A"}, "left and right must name two devices"),
    ],
)
def test_bad_spacemouse_settings_are_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        SpaceMouseConfig(**changes)


def test_two_real_spacemice_are_read():
    hid = pytest.importorskip(
        "hid", reason="hidapi is not installed (pip install 'rtff[spacemouse]')"
    )
    if len(list_spacemice(hid)) < 2:
        pytest.skip("needs two SpaceMice connected")
    with SpaceMousePair(SpaceMouseConfig(event_keys=False)) as device:
        reading = device.read()
    assert not reading.fault
    assert np.all(np.abs(reading.left.twist) <= 1.0)
