import dataclasses

import numpy as np
import yaml

from app.cli import main
from app.commands.calibrate_camera import camera_section, write_pose
from app.config_files import load_config
from hardware.cell import CameraPose
from hardware.sim.camera import look_at


def test_the_simulated_cell_is_calibrated_and_the_written_config_gives_the_pose(tmp_path, capsys):
    out = tmp_path / "calibrated.yaml"
    assert main(["calibrate-camera", "--frames", "2", "--write", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "result          accepted" in printed and "corners         24 of 24" in printed
    error_mm = float(printed.split("error           ")[1].split(" mm")[0])
    assert error_mm < 1.5
    config = load_config(out)
    position = [float(v) for v in printed.split("camera position [")[1].split("]")[0].split(",")]
    np.testing.assert_allclose(config.cell.camera.camera_to_world[:3, 3], position, atol=1e-4)
    np.testing.assert_allclose(
        config.cell.camera.camera_to_world, load_config().cell.camera.camera_to_world, atol=2e-3
    )


def test_a_board_out_of_view_is_refused_with_one_line(tmp_path, capsys):
    out = tmp_path / "calibrated.yaml"
    flags = ["--frames", "1", "--board-center", "1.2", "0.9", "--write", str(out)]
    assert main(["calibrate-camera", *flags]) == 1
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "refused: 0 board corners detected" in error[0]
    assert not out.exists()


def test_a_real_cell_file_gets_its_camera_pose_and_keeps_its_other_keys(tmp_path):
    path = tmp_path / "cell.yaml"
    cell = {"type": "can", "can": {"interface": "virtual"}, "camera": {"type": "recorded"}}
    path.write_text(yaml.safe_dump({"cell": cell, "task": {"seed": 4}}))
    config = load_config(path)
    pose = CameraPose((0.1, -0.2, 1.1), (3.0, 0.1, -0.05))
    write_pose(path, config, pose)
    again = load_config(path)
    assert again.task.seed == 4 and again.cell.can.interface == "virtual"
    assert again.cell.camera.pose == pose


def test_a_simulated_camera_section_reproduces_a_tilted_pose():
    pose = CameraPose.from_matrix(look_at((0.2, -0.4, 1.2), (0.05, 0.02, 0.0), (0.3, 1.0, 0.0)))
    config = load_config()
    section = camera_section(config, pose)
    camera = dataclasses.replace(config.cell.camera, **section)
    np.testing.assert_allclose(camera.camera_to_world, pose.camera_to_world, atol=1e-9)
