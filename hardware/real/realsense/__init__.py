"""Intel RealSense RGB-D cameras (L515, D4xx) through LeRobot's camera (``camera.type: realsense``).

:mod:`~hardware.real.realsense.camera` is the plug-in module: importing it registers the kind
(its config and driver live there, as the simulated camera's do). pyrealsense2
(``pip install 'rtff[realsense]'``) is needed only to connect.
"""
