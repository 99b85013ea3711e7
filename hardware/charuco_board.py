"""A printed ChArUco calibration board lying on the table: its pattern and its pose in Σw.

:class:`CharucoBoardConfig` describes the physical board (squares, square and marker sizes, the
ArUco dictionary, the white paper margin around the squares) and where it lies on the table
(its centre and yaw in Σw). The simulator renders it (:mod:`hardware.sim.render`); the
calibration (:mod:`perception.camera_calibration`) detects it and turns the board's pose in the
camera frame into the camera's pose in Σw with :meth:`CharucoBoardConfig.board_to_world`.

The board frame is OpenCV's: its origin is the outer corner of the top-left square of the
printed pattern, x runs along the top row of squares, y down the first column, and z into the
paper. Lying face up on the table, z points down into the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

DICTIONARIES = {
    name: getattr(cv2.aruco, name)
    for name in sorted(vars(cv2.aruco))
    if name.startswith(("DICT_4X4_", "DICT_5X5_", "DICT_6X6_", "DICT_7X7_"))
}
"""The ArUco dictionaries a board may use, by OpenCV's name (``DICT_5X5_100``, ...)."""


@dataclass(frozen=True)
class CharucoBoardConfig:
    """A ChArUco board lying face up on the table top (z = 0).

    Attributes:
        squares: (columns, rows) of chessboard squares.
        square_m: side of one square as printed, metres.
        marker_m: side of one ArUco marker as printed, metres (smaller than a square).
        dictionary: the ArUco dictionary's OpenCV name, e.g. ``DICT_5X5_100``.
        margin_m: white paper around the squares, metres.
        center_m: (x, y) of the centre of the squares in Σw, metres (the default lies beside
            the simulated panel's start, clear of the arms).
        yaw_deg: angle from Σw's x axis to the board's x axis (along its top row), degrees.
    """

    squares: tuple[int, int] = (7, 5)
    square_m: float = 0.055
    marker_m: float = 0.041
    dictionary: str = "DICT_5X5_100"
    margin_m: float = 0.01
    center_m: tuple[float, float] = (0.35, 0.3)
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        squares = tuple(int(n) for n in self.squares)
        if len(squares) != 2 or min(squares) < 2:
            raise ValueError(f"squares must be two counts >= 2, got {self.squares}")
        object.__setattr__(self, "squares", squares)
        if not (math.isfinite(self.square_m) and self.square_m > 0):
            raise ValueError(f"square_m must be > 0, got {self.square_m}")
        if not (math.isfinite(self.marker_m) and 0 < self.marker_m < self.square_m):
            raise ValueError(
                f"marker_m must lie in (0, square_m = {self.square_m}), got {self.marker_m}"
            )
        if self.dictionary not in DICTIONARIES:
            raise ValueError(
                f"dictionary must be one of {', '.join(DICTIONARIES)}, got {self.dictionary!r}"
            )
        markers = squares[0] * squares[1] // 2
        available = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary])
        if markers > available.bytesList.shape[0]:
            raise ValueError(
                f"dictionary {self.dictionary} has {available.bytesList.shape[0]} markers, the "
                f"board of {squares[0]}x{squares[1]} squares needs {markers}"
            )
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise ValueError(f"margin_m must be >= 0, got {self.margin_m}")
        center = tuple(float(v) for v in self.center_m)
        if len(center) != 2 or not all(math.isfinite(v) for v in center):
            raise ValueError(f"center_m must be two finite numbers, got {self.center_m}")
        object.__setattr__(self, "center_m", center)
        if not math.isfinite(self.yaw_deg):
            raise ValueError(f"yaw_deg must be finite, got {self.yaw_deg}")

    @property
    def size_m(self) -> tuple[float, float]:
        """(x, y) extent of the squares, metres (the paper adds ``margin_m`` on every side)."""
        return self.squares[0] * self.square_m, self.squares[1] * self.square_m

    def opencv_board(self) -> cv2.aruco.CharucoBoard:
        """The board as OpenCV's :class:`cv2.aruco.CharucoBoard` (object points in metres)."""
        dictionary = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary])
        return cv2.aruco.CharucoBoard(self.squares, self.square_m, self.marker_m, dictionary)

    def board_to_world(self) -> np.ndarray:
        """(4, 4) transform from the board frame to Σw (see the module for the board frame)."""
        yaw = math.radians(self.yaw_deg)
        c, s = math.cos(yaw), math.sin(yaw)
        x_axis = np.array([c, s, 0.0])
        y_axis = np.array([s, -c, 0.0])  # down the columns: against Σw's y at yaw 0
        width, height = self.size_m
        transform = np.eye(4)
        transform[:3, 0], transform[:3, 1], transform[:3, 2] = x_axis, y_axis, [0.0, 0.0, -1.0]
        transform[:2, 3] = np.asarray(self.center_m) - width / 2 * x_axis[:2]
        transform[:2, 3] -= height / 2 * y_axis[:2]
        return transform

    def pattern(self, pixels_per_square: int = 100) -> np.ndarray:
        """The printed sheet as a grey image, squares and margin, 0 black and 255 white.

        Pixel ``(row, column)`` covers board coordinates ``x`` in ``(column - m) / p * square``
        and ``y`` in ``(row - m) / p * square`` over one pixel, with ``p`` the pixels per
        square and ``m`` the margin in pixels (``round(margin_m / square_m * p)``).
        """
        if pixels_per_square < 10:
            raise ValueError(f"pixels_per_square must be >= 10, got {pixels_per_square}")
        columns, rows = self.squares
        squares = self.opencv_board().generateImage(
            (columns * pixels_per_square, rows * pixels_per_square), marginSize=0, borderBits=1
        )
        margin = round(self.margin_m / self.square_m * pixels_per_square)
        return cv2.copyMakeBorder(squares, *(margin,) * 4, cv2.BORDER_CONSTANT, value=255)
