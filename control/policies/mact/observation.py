"""The observation and action adapters between the coarse phase and a MACT demonstration frame.

:func:`observation_arrays` turns the coarse policy's observation ``s_t`` into the arrays of one
frame (:mod:`control.policies.mact.features`); the demonstration recorder stores them and MACT
reads the same arrays at run time, so what it is trained on is what it sees. :func:`action_array`
and :func:`command_from_action` map the 8-D action both ways.
"""

from __future__ import annotations

import numpy as np

from control.policies.base import CoarseObservation
from control.policies.mact.features import (
    DEPTH,
    MESH,
    SEGMENTED_DEPTH,
    STATE,
    TARGET_ERROR,
    DepthEncoding,
)
from hardware.interfaces import ArmCommand, DualArmCommand
from perception.segmentation import Segmenter


def observation_arrays(
    observation: CoarseObservation,
    encoding: DepthEncoding,
    depth_size: tuple[int, int],
    segmenter: Segmenter | None = None,
) -> dict[str, np.ndarray]:
    """The float32 arrays of a frame's observation features.

    Args:
        observation: the coarse policy's observation.
        encoding: how depth is stored.
        depth_size: the camera's ``(height, width)``; the depth is zeros before the first frame.
        segmenter: masks the fabric for ``D^SEG``; None leaves the segmented depth out.
    """
    arms, estimate, frame = observation.arms, observation.estimate, observation.frame
    shape = encoding.shape(*depth_size)
    if frame is None:
        depth = segmented = np.zeros(shape, dtype=np.float32)
    else:
        depth = encoding.encode(frame.depth)
        if segmenter is not None:
            mask = segmenter.segment(frame, [arms.left, arms.right])
            segmented = encoding.encode(np.where(mask, frame.depth, 0.0))
    arrays = {
        DEPTH: depth,
        STATE: arms.as_vector().astype(np.float32),
        MESH: np.asarray(estimate.vertices, dtype=np.float32),
        TARGET_ERROR: np.concatenate([observation.target, estimate.errors], axis=1).astype(
            np.float32
        ),
    }
    if segmenter is not None:
        arrays[SEGMENTED_DEPTH] = segmented
    return arrays


def action_array(command: DualArmCommand) -> np.ndarray:
    """The (8,) float32 action ``a_t`` of a dual-arm command."""
    return command.as_vector().astype(np.float32)


def command_from_action(action: np.ndarray) -> DualArmCommand:
    """The dual-arm command of a predicted 8-D action; a negative force set-point lifts (0 N)."""
    values = np.asarray(action, dtype=float).reshape(8)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"the predicted action is not finite: {values}")
    left, right = values[:4].copy(), values[4:].copy()
    left[3], right[3] = max(left[3], 0.0), max(right[3], 0.0)
    return DualArmCommand(ArmCommand(*left), ArmCommand(*right))
