"""``rtff calibrate-camera``: the camera's pose on the table from a ChArUco board lying on it.

The frames come from the configured cell's camera. A simulated cell (the default) renders the
board at its pose on the table beside the panel's wrinkled start and prints the simulated
camera's true pose with the calibration's error. A real cell's camera driver is built with a
placeholder pose (``CameraPose()``, or the pose it already has) so that it delivers frames; the
calibration reads only their pixels, depth and intrinsics (see
:mod:`perception.camera_calibration`).

``--write FILE`` writes the result into a config file (created if missing; other keys are kept,
comments are not): a real cell's ``cell.camera.pose`` (``position_m``, ``rotation_vector_rad``),
or for a simulated cell the camera's ``cell.camera.position``, ``target`` (where the optical
axis meets the table) and ``up`` (the image's up direction), which give the same pose.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.commands._arguments import check_output_file, count, finite, index, positive

if TYPE_CHECKING:
    import numpy as np

    from app.config import RunConfig
    from hardware.cell import CameraPose
    from hardware.charuco_board import CharucoBoardConfig
    from hardware.interfaces import RgbdFrame

NAME = "calibrate-camera"
ORDER = 65
HELP = "find the camera's pose on the table from a ChArUco board"
DESCRIPTION = (
    "Detect a ChArUco board lying at a known pose on the table in the cell camera's frames, "
    "solve the board's pose, fit the table plane in depth, check that both agree, print the "
    "report and the camera's pose in the table frame; a poor calibration is refused with its "
    "reason (exit status 1). --write puts the pose into a config file."
)
EXAMPLES = """\
rtff calibrate-camera                                   # the simulated cell, the default board
rtff calibrate-camera --write runs/calibrated.yaml      # and write the pose into a config file
rtff calibrate-camera --config cell.yaml --write cell.yaml --board-center 0.1 0.2
rtff calibrate-camera --board-squares 7 5 --square-mm 55 --marker-mm 41 --dictionary DICT_5X5_100
rtff calibrate-camera --set cell.camera.position=[0.1,-0.3,1.2]   # a simulated camera elsewhere
"""

BOARD_FLAGS = {
    "board_squares": "squares",
    "square_mm": "square_m",
    "marker_mm": "marker_m",
    "dictionary": "dictionary",
    "board_center": "center_m",
    "board_yaw": "yaw_deg",
}
"""Flag attribute -> the :class:`~hardware.charuco_board.CharucoBoardConfig` field it sets."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff calibrate-camera``."""
    from app.config_files import add_config_arguments
    from hardware.charuco_board import CharucoBoardConfig

    default = CharucoBoardConfig()
    add_config_arguments(parser)
    parser.add_argument(
        "--frames", type=count, default=5, help="frames averaged into the calibration"
    )
    parser.add_argument("--seed", type=index, help="task.seed: the simulated cell's seed")
    parser.add_argument(
        "--board-squares",
        type=int,
        nargs=2,
        metavar=("COLUMNS", "ROWS"),
        help=f"chessboard squares of the board (default: {default.squares[0]} "
        f"{default.squares[1]})",
    )
    parser.add_argument(
        "--square-mm",
        type=positive,
        help=f"side of a square as printed, mm (default: {default.square_m * 1e3:g})",
    )
    parser.add_argument(
        "--marker-mm",
        type=positive,
        help=f"side of a marker as printed, mm (default: {default.marker_m * 1e3:g})",
    )
    parser.add_argument(
        "--dictionary", help=f"ArUco dictionary of the markers (default: {default.dictionary})"
    )
    parser.add_argument(
        "--board-center",
        type=finite,
        nargs=2,
        metavar=("X", "Y"),
        help="centre of the board's squares on the table, m in the table frame (default: "
        f"{default.center_m[0]:g} {default.center_m[1]:g})",
    )
    parser.add_argument(
        "--board-yaw",
        type=finite,
        metavar="DEG",
        help="angle from the table's x axis to the board's top row, degrees (default: "
        f"{default.yaw_deg:g})",
    )
    parser.add_argument(
        "--write",
        type=Path,
        metavar="FILE",
        help="write the pose into this config file (created if missing, other keys kept)",
    )


def board_of(args: argparse.Namespace, base: CharucoBoardConfig | None) -> CharucoBoardConfig:
    """The board the flags describe, over ``base`` (the config's board, else the default)."""
    from dataclasses import replace

    from hardware.charuco_board import CharucoBoardConfig

    changes: dict[str, Any] = {}
    for flag, name in BOARD_FLAGS.items():
        value = getattr(args, flag)
        if value is None:
            continue
        if flag.endswith("_mm"):
            value = value / 1e3
        changes[name] = tuple(value) if isinstance(value, list) else value
    try:
        return replace(base or CharucoBoardConfig(), **changes)
    except ValueError as error:
        raise ValueError(f"board: {error}") from None


def run(args: argparse.Namespace) -> int:
    """Calibrate, print the report; 1 when the calibration is refused."""
    import sys

    from app.config_files import config_from_arguments
    from perception.camera_calibration import calibrate_camera

    shortcuts = [] if args.seed is None else [("task.seed", args.seed)]
    config = config_from_arguments(args, shortcuts, flags={"task.seed": "--seed"})
    if args.write is not None:
        check_output_file("--write", args.write)
    simulated = _is_simulated(config)
    camera_config = getattr(config.cell, "camera", None)
    board = board_of(args, camera_config.board if simulated else None)
    if simulated:
        frames, truth = _simulated_frames(config, board, args.frames)
    else:
        frames, truth = _real_frames(config, args.frames), None
    result = calibrate_camera(frames, board)
    for line in result.report_lines():
        print(line)
    if truth is not None and result.pose is not None:
        translation, rotation = pose_error(result.pose.camera_to_world, truth)
        print(f"simulated truth position [{', '.join(f'{v:.4f}' for v in truth[:3, 3])}] m")
        print(f"error           {translation * 1e3:.2f} mm, {rotation:.3f} deg")
    if not result.accepted:
        print(f"rtff calibrate-camera: refused: {result.refusal}", file=sys.stderr)
        return 1
    if args.write is not None:
        write_pose(args.write, config, result.pose)
        print(f"written         {args.write} ({_written_keys(simulated)})")
    return 0


def pose_error(camera_to_world: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Distance between two poses' optical centres (m) and the angle between them (degrees)."""
    import numpy as np

    translation = float(np.linalg.norm(camera_to_world[:3, 3] - truth[:3, 3]))
    relative = camera_to_world[:3, :3].T @ truth[:3, :3]
    cosine = float(np.clip((np.trace(relative) - 1.0) / 2.0, -1.0, 1.0))
    return translation, math.degrees(math.acos(cosine))


def _is_simulated(config: RunConfig) -> bool:
    from hardware.sim.cell import SimCellConfig

    return isinstance(config.cell, SimCellConfig)


def _simulated_frames(
    config: RunConfig, board: CharucoBoardConfig, frames: int
) -> tuple[list[RgbdFrame], np.ndarray]:
    """Frames of the simulated cell with ``board`` on its table (one control period apart)."""
    from dataclasses import replace

    from control.impedance import ImpedanceController
    from hardware.cell import EpisodeStart

    camera = replace(config.cell.camera, board=board)
    cell_config = replace(config.cell, camera=camera)
    pad_laws = (ImpedanceController(config.impedance), ImpedanceController(config.impedance))
    template = config.panel.load()
    cell = cell_config.build(template, pad_laws, config.control_rate_hz, config.task.seed)
    cell.start(EpisodeStart(config.task.seed, config.task.orientation_deg))
    try:
        read = []
        for k in range(frames):
            if k:
                cell.advance()
            read.append(cell.camera.read())
    finally:
        cell.close()
    return read, camera.camera_to_world


def _real_frames(config: RunConfig, frames: int) -> list[RgbdFrame]:
    """Frames of a real cell's camera, uncalibrated (see the module)."""
    from dataclasses import replace

    from hardware.cell import CameraDriverConfig, CameraPose

    camera_config = getattr(config.cell, "camera", None)
    if not isinstance(camera_config, CameraDriverConfig):
        kind = type(config.cell).__name__
        raise ValueError(f"cell: {kind} has no camera driver (cell.camera) to calibrate")
    # the calibration reads pixels, depth and intrinsics only, never the frame's pose
    camera = replace(camera_config, pose=camera_config.pose or CameraPose()).build()
    read = getattr(camera, "read_uncalibrated", camera.read)
    camera.connect()
    try:
        return [read() for _ in range(frames)]
    finally:
        camera.disconnect()


def _written_keys(simulated: bool) -> str:
    if simulated:
        return "cell.camera.position, cell.camera.target, cell.camera.up"
    return "cell.camera.pose"


def camera_section(config: RunConfig, pose: CameraPose) -> dict[str, Any]:
    """The keys of ``cell.camera`` that give a camera ``pose`` in ``config``'s kind of cell."""
    import numpy as np

    transform = pose.camera_to_world
    if not _is_simulated(config):
        return {
            "pose": {
                "position_m": [float(v) for v in pose.position_m],
                "rotation_vector_rad": [float(v) for v in pose.rotation_vector_rad],
            }
        }
    position, axis = transform[:3, 3], transform[:3, 2]
    # the optical axis' point on the table; a camera looking up or level keeps a point 1 m ahead
    along = -position[2] / axis[2] if axis[2] < -1e-6 else 1.0
    target = position + along * axis
    up = -transform[:3, 1]
    return {
        "position": [float(v) for v in position],
        "target": [float(v) for v in np.round(target, 9)],
        "up": [float(v) for v in up],
    }


def write_pose(path: Path, config: RunConfig, pose: CameraPose) -> None:
    """Write ``pose`` into the config file ``path`` (see the module), keeping its other keys."""
    import yaml

    from app.config_files import encode, read_yaml

    data = read_yaml(path) if path.exists() else {}
    cell = data.setdefault("cell", {})
    if not isinstance(cell, dict):
        raise ValueError(f"--write {path}: its cell key is not a section")
    cell.setdefault("type", encode(config)["cell"]["type"])
    camera = cell.setdefault("camera", {})
    if not isinstance(camera, dict):
        raise ValueError(f"--write {path}: its cell.camera key is not a section")
    if not _is_simulated(config):
        camera.setdefault("type", encode(config)["cell"]["camera"]["type"])
    camera.update(camera_section(config, pose))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True))
