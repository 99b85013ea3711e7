"""A wheel of rtff carries what a run needs and finds it through the package, not the checkout."""

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE_DATA = (
    "app/configs/default.yaml",
    "perception/data/tshirt_front_panel.dxf",
    "perception/data/tshirt_front_panel.keypoints.json",
    "perception/data/tshirt_pattern_astm.dxf",
    "perception/checkpoints/gat_default.safetensors",
    "perception/checkpoints/gat_default.md",
    "perception/checkpoints/gat_any.safetensors",
    "perception/checkpoints/gat_any.md",
    "hardware/real/can/rtff_cell.dbc",
)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    command = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation"]
    # setuptools builds in the checkout: a stale rtff.egg-info there would shadow the installed
    # metadata (its entry points) for every later process started in the checkout
    made = [p for p in (ROOT / "build", ROOT / "rtff.egg-info") if not p.exists()]
    subprocess.run([*command, "--quiet", "-w", str(out), str(ROOT)], check=True)
    for path in made:
        shutil.rmtree(path, ignore_errors=True)
    (path,) = out.glob("rtff-*.whl")
    return path


def test_the_wheel_holds_the_package_data_and_entry_points_and_no_tests(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        (entry_points,) = (n for n in names if n.endswith(".dist-info/entry_points.txt"))
        entries = archive.read(entry_points).decode()
    assert set(PACKAGE_DATA) <= names
    assert not any(n.startswith(("tests/", "benchmarks/", "scripts/")) for n in names)
    assert "rtff = app.cli:main" in entries and "[rtff.plugins]" in entries


def test_an_installed_wheel_finds_its_config_panels_and_checkpoint_in_the_package(wheel, tmp_path):
    site = tmp_path / "site"
    install = [sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target"]
    subprocess.run([*install, str(site), str(wheel)], check=True)
    probe = (
        "import app, app.config as c, app.config_files as f, perception.template as t\n"
        "print(app.__file__)\n"
        "for path in (c.SHIPPED_CHECKPOINT, f.packaged_config(), t.default_panel_path()):\n"
        "    print(path.is_file(), path)\n"
    )
    environment = {**os.environ, "PYTHONPATH": str(site)}
    result = subprocess.run(
        [sys.executable, "-c", probe],
        cwd=tmp_path,
        env=environment,
        capture_output=True,
        text=True,
        check=True,
    )
    module, *paths = result.stdout.splitlines()
    assert module.startswith(str(site))  # the installed copy, not the checkout
    assert len(paths) == 3
    for line in paths:
        found, path = line.split(" ", 1)
        assert found == "True" and path.startswith(str(site)), line
