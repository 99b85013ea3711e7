"""Regenerate the shipped T-shirt front panel outline (perception/data/tshirt_front_panel.dxf).

The panel is 400 mm wide and 550 mm tall: a straight hem, straight sides up to the underarm,
scooped armholes (arcs), sloped shoulders and a scooped front neckline (arc). The keypoints of the
method (neckline, shoulders, armholes, hem corners, hem centre) go to the sidecar JSON.

Run: .venv/bin/python scripts/make_default_panel.py
"""

import json
from pathlib import Path

import numpy as np

from perception.outline import write_outline_dxf

DATA = Path(__file__).resolve().parents[1] / "perception" / "data"

# (x, y) in mm, counter-clockwise from the left hem corner; bulge of the segment that starts there.
VERTICES_MM = [
    ((-200.0, 0.0), 0.0),  # left hem corner -> right hem corner
    ((200.0, 0.0), 0.0),  # right side
    ((200.0, 340.0), -0.30),  # right armhole, scooped inwards
    ((150.0, 500.0), 0.0),  # right shoulder
    ((75.0, 550.0), -80.0 / 75.0),  # front neckline, 80 mm deep
    ((-75.0, 550.0), 0.0),  # left shoulder
    ((-150.0, 500.0), -0.30),  # left armhole
    ((-200.0, 340.0), 0.0),  # left side
]

KEYPOINTS_MM = {
    "neckline": [0.0, 470.0],
    "left_neck": [-75.0, 550.0],
    "right_neck": [75.0, 550.0],
    "left_shoulder": [-150.0, 500.0],
    "right_shoulder": [150.0, 500.0],
    "left_armhole": [-200.0, 340.0],
    "right_armhole": [200.0, 340.0],
    "left_hem_corner": [-200.0, 0.0],
    "right_hem_corner": [200.0, 0.0],
    "hem_center": [0.0, 0.0],
}

if __name__ == "__main__":
    points = np.array([p for p, _ in VERTICES_MM]) / 1000.0
    bulges = np.array([b for _, b in VERTICES_MM])
    write_outline_dxf(DATA / "tshirt_front_panel.dxf", points, units="mm", bulges=bulges)
    sidecar = {"units": "mm", "keypoints": KEYPOINTS_MM}
    (DATA / "tshirt_front_panel.keypoints.json").write_text(json.dumps(sidecar, indent=2) + "\n")
    print(f"wrote {DATA / 'tshirt_front_panel.dxf'} and its keypoints")
