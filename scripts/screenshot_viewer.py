"""Screenshot the rerun viewer on a recording, as the README's picture of ``make run``'s recording.

The viewer runs on a virtual X screen (Xvfb) with Vulkan on Mesa's software rasteriser (Debian:
``apt-get install xvfb mesa-vulkan-drivers``; the viewer's OpenGL renderer cannot show float
depth). It opens the recording on the recording's own blueprint; once the whole file has loaded
(``--wait`` seconds) the screen is grabbed, so the picture shows the time cursor the blueprint
sets at the episode's end.

Run: .venv/bin/python scripts/screenshot_viewer.py runs/episode_seed0.rrd docs/images/viewer.png
"""

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from PIL import Image, ImageGrab

RERUN = Path(sys.executable).with_name("rerun")
DISPLAY = ":97"


def screenshot(recording: Path, png: Path, window: tuple[int, int], wait_s: float, width: int):
    """Write the viewer's picture of ``recording`` to ``png``, scaled down to ``width`` pixels."""
    if shutil.which("Xvfb") is None:
        sys.exit("Xvfb is not installed (apt-get install xvfb mesa-vulkan-drivers)")
    screen = subprocess.Popen(
        # Twice the window, so the pointer (at the screen's centre) hovers over nothing.
        ["Xvfb", DISPLAY, "-screen", "0", f"{2 * window[0] + 8}x{2 * window[1] + 8}x24"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    viewer = None
    try:
        time.sleep(1.0)
        viewer = subprocess.Popen(
            [str(RERUN), str(recording), "--renderer", "vulkan"]
            + ["--window-size", f"{window[0]}x{window[1]}"],
            env={**os.environ, "DISPLAY": DISPLAY},
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(wait_s)
        if viewer.poll() is not None:
            sys.exit(f"the viewer exited early (status {viewer.returncode})")
        image = ImageGrab.grab(xdisplay=DISPLAY).convert("RGB").crop((0, 0, *window))
    finally:
        for process in (viewer, screen):
            if process is not None:
                process.terminate()
                process.wait(timeout=10)
    png.parent.mkdir(parents=True, exist_ok=True)
    height = round(image.height * width / image.width)
    image.resize((width, height), Image.LANCZOS).save(png, optimize=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="the .rrd file")
    parser.add_argument("png", type=Path, help="the picture to write")
    parser.add_argument("--window", default="1800x1000", help="viewer window, pixels")
    parser.add_argument("--wait", type=float, default=40.0, help="seconds to let the file load")
    parser.add_argument("--width", type=int, default=1800, help="width of the PNG, pixels")
    args = parser.parse_args()
    size = tuple(int(side) for side in args.window.split("x"))
    screenshot(args.recording, args.png, size, args.wait, args.width)
