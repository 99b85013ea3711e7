"""The keyboard layout of teleoperation: which key does what (plain data, cheap to import).

Keys are named as :mod:`hardware.teleop.keys` names them: a printable character in lower case
(its upper case, typed with shift, moves at full speed), or one of ``tab``, ``space``,
``enter``, ``backspace``, ``esc``.
"""

from __future__ import annotations

MOTION_KEYS: dict[str, tuple[str, int, int]] = {
    # key: (pad, axis of (x, y, yaw), sign)
    "d": ("left", 0, +1),
    "a": ("left", 0, -1),
    "w": ("left", 1, +1),
    "s": ("left", 1, -1),
    "q": ("left", 2, +1),
    "e": ("left", 2, -1),
    "l": ("right", 0, +1),
    "j": ("right", 0, -1),
    "i": ("right", 1, +1),
    "k": ("right", 1, -1),
    "u": ("right", 2, +1),
    "o": ("right", 2, -1),
}
"""Keys that move a pad while held."""

PRESS_KEYS: dict[str, str] = {"z": "left", "m": "right"}
"""Keys that toggle a pad's press (press at its force level, or lift)."""

FORCE_KEYS: dict[str, tuple[str, int]] = {
    "x": ("left", -1),
    "c": ("left", +1),
    ",": ("right", -1),
    ".": ("right", +1),
}
"""Keys that lower or raise a pad's force level by one step."""

ENABLE_KEY = "tab"
"""Toggles the deadman (both pads enabled or not)."""
STOP_KEY = "space"
"""Stops all motion and releases the deadman."""
QUIT_KEY = "esc"
"""Ends the session (the pads are lifted)."""
EVENT_KEYS: dict[str, str] = {
    "enter": "success",
    "backspace": "failure",
    "r": "rewrinkle",
    STOP_KEY: "stop",
    QUIT_KEY: "quit",
}
"""Keys that raise an operator event (values: :class:`hardware.teleop.device.TeleopEvent`)."""

LAYOUT = """\
keyboard layout (terminal; Σw: x right, y away from the arms, yaw counter-clockwise)
  left pad    w/s +y/-y   a/d -x/+x   q/e yaw +/-   z press on/off   x/c force -/+
  right pad   i/k +y/-y   j/l -x/+x   u/o yaw +/-   m press on/off   ,/. force -/+
  shift+key   full speed (a plain key moves at the keyboard's speed fraction)
  tab         deadman on/off (nothing moves while it is off)
  space       stop: all motion stops and the deadman goes off
  esc         quit (the pads are lifted); ctrl-c does the same
  demonstrations (rtff collect-demos --teleop keyboard):
  enter       end the episode as a success     backspace   end it as a failure
  r           re-wrinkle a flattened region now (a perturbation, marked in the metadata)
"""
"""The layout as printed by ``rtff teleop --keyboard`` and shown in its ``--help``."""
