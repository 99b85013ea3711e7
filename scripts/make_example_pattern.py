"""Regenerate the shipped example garment pattern (perception/data/tshirt_pattern_astm.dxf).

It is the tests' graded T-shirt pattern (``tests/pattern_files.py``) in the ASTM D6673
conventions: FRONT (cut on the fold, with notches, a grain line and a drill hole) and SLEEVE
(inserted turned by 30 degrees), each in sizes S, M and L, in inches, with every cut line split
into four polylines. It lets ``rtff template ... --list`` and ``rtff run --template ... --piece``
be tried without a CAD system.

Run: .venv/bin/python scripts/make_example_pattern.py
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from pattern_files import tee_pattern  # noqa: E402

if __name__ == "__main__":
    path = tee_pattern(ROOT / "perception" / "data" / "tshirt_pattern_astm.dxf", astm=True)
    print(f"wrote {path}")
