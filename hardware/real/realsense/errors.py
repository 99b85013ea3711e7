"""What the RealSense camera raises: one-line errors that say what is wrong and what to do."""

from __future__ import annotations

INSTALL_HINT = "pip install 'rtff[realsense]'"


class RealSenseUnavailableError(ConnectionError):
    """The camera cannot be opened: pyrealsense2 is missing, or no such device is connected."""


class CameraLinkLostError(ConnectionError):
    """The camera stopped delivering frames and could not be reopened within the attempts."""


class UncalibratedCameraError(ValueError):
    """A frame for perception was asked of a camera whose pose in Σw is not known."""
