"""Operator input devices for teleoperation: the keyboard here, two SpaceMice in ``hardware.real``.

:mod:`hardware.teleop.device` holds the Protocol, the value of one reading and the config choice
the devices register on; :mod:`hardware.teleop.keys` the key sources (a terminal, a scripted
stream); :mod:`hardware.teleop.keymap` the keyboard layout; :mod:`hardware.teleop.keyboard` the
keyboard device.
"""
