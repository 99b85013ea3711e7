"""Screenshot the rerun viewer on a recording, as the README's picture of ``make run``'s recording.

The viewer runs under a virtual X screen (Xvfb) with Vulkan on Mesa's software rasteriser
(Debian: ``apt-get install xvfb mesa-vulkan-drivers``); its OpenGL renderer cannot show float
depth. The viewer opens the recording on its own blueprint and writes the PNG, then quits.

Run: .venv/bin/python scripts/screenshot_viewer.py runs/episode_seed0.rrd docs/images/viewer.png
"""

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from PIL import Image

RERUN = Path(sys.executable).with_name("rerun")


def screenshot(recording: Path, png: Path, window: str, width: int) -> None:
    """Write the viewer's picture of ``recording`` to ``png``, scaled down to ``width`` pixels."""
    if shutil.which("xvfb-run") is None:
        sys.exit("xvfb-run is not installed (apt-get install xvfb mesa-vulkan-drivers)")
    png.parent.mkdir(parents=True, exist_ok=True)
    command = [
        "xvfb-run", "-a", "-s", "-screen 0 3840x2160x24",
        str(RERUN), str(recording), "--renderer", "vulkan",
        "--window-size", window, "--screenshot-to", str(png),
    ]  # fmt: skip
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    image = Image.open(png).convert("RGB")
    height = round(image.height * width / image.width)
    image.resize((width, height), Image.LANCZOS).save(png, optimize=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="the .rrd file")
    parser.add_argument("png", type=Path, help="the picture to write")
    parser.add_argument("--window", default="1800x1000", help="viewer window, logical points")
    parser.add_argument("--width", type=int, default=2400, help="width of the PNG, pixels")
    args = parser.parse_args()
    screenshot(args.recording, args.png, args.window, args.width)
