"""A :class:`~hardware.charuco_board.CharucoBoardConfig` as the renderer's table texture."""

from __future__ import annotations

import numpy as np

from hardware.charuco_board import CharucoBoardConfig
from hardware.sim.render import Shading, TableTexture

PIXELS_PER_SQUARE = 100
"""Texture resolution of a board's squares (fine enough for the marker bits at any view)."""


def board_texture(board: CharucoBoardConfig, shading: Shading) -> TableTexture:
    """The printed board (paper and ink colours of ``shading``) lying at its pose on the table."""
    grey = board.pattern(PIXELS_PER_SQUARE).astype(float)[..., None] / 255.0
    paper = np.asarray(shading.paper_rgb, dtype=float)
    ink = np.asarray(shading.ink_rgb, dtype=float)
    albedo = np.round(ink + grey * (paper - ink)).astype(np.uint8)
    to_world = board.board_to_world()
    axes, origin = to_world[:2, :2], to_world[:2, 3]
    scale = PIXELS_PER_SQUARE / board.square_m
    margin = round(board.margin_m / board.square_m * PIXELS_PER_SQUARE)
    # (column, row) = scale * (board x, board y) + margin, with board xy = axesᵀ (world xy - origin)
    linear = scale * axes.T
    return TableTexture(albedo, np.column_stack([linear, margin - linear @ origin]))
