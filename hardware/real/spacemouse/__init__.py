"""Two 3Dconnexion SpaceMice as the teleoperation device, read over HID (the optional hidapi).

See :mod:`hardware.real.spacemouse.device`; install with ``pip install 'rtff[spacemouse]'``.
"""
