"""The features of a MACT demonstration frame, as LeRobot dataset features.

One frame per control tick (20 Hz) holds the observation ``s_t`` the coarse policy sees and the
action it took:

=============================  ==============  =================================================
key                            shape           meaning
=============================  ==============  =================================================
``observation.depth``          (1, H, W)       the raw depth ``D_t``, m (0: no return)
``observation.segmented_depth``  (1, H, W)     ``D^SEG``: the depth where the fabric is, else 0
``observation.state``          (24,)           ``m_t``: per arm 6-D pose and 6-D wrench
``observation.mesh``           (N, 3)          the estimated mesh ``V̂`` in Σw, m
``observation.target_error``   (N, 6)          ``M* ⊕ E_t``: target vertices and their errors, m
``action``                     (8,)            ``a_t = [v_x, v_y, ω_z, F_z^d]`` per arm
=============================  ==============  =================================================

LeRobot 0.4.4 has image and video features for 8-bit colour only, so depth is stored as a
float32 array feature in metres, block-averaged over valid pixels down to ``H x W`` (the
camera's resolution divided by :attr:`DepthEncoding.factor`; a block with no valid pixel is 0).
Float32 keeps depth exact to the sensor's quantisation; what is lost is resolution only, and the
frames stay in the dataset's parquet files, which LeRobot's loader reads without decoding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEPTH = "observation.depth"
SEGMENTED_DEPTH = "observation.segmented_depth"
STATE = "observation.state"
MESH = "observation.mesh"
TARGET_ERROR = "observation.target_error"
ACTION = "action"

ARM_SIDES = ("left", "right")
STATE_NAMES = tuple(
    f"{side}.{name}"
    for side in ARM_SIDES
    for name in ("x", "y", "z", "roll", "pitch", "yaw", "fx", "fy", "fz", "tx", "ty", "tz")
)
ACTION_NAMES = tuple(f"{side}.{name}" for side in ARM_SIDES for name in ("vx", "vy", "wz", "fz"))


@dataclass(frozen=True)
class DepthEncoding:
    """How a camera's depth image is stored in a demonstration frame.

    Attributes:
        factor: the camera's width and height are divided by this (block averaging).
    """

    factor: int = 5

    def __post_init__(self) -> None:
        if not (isinstance(self.factor, int) and self.factor >= 1):
            raise ValueError(f"depth factor must be an integer >= 1, got {self.factor!r}")

    def shape(self, height: int, width: int) -> tuple[int, int, int]:
        """The stored ``(1, H, W)`` shape of a ``height`` x ``width`` camera's depth."""
        if height % self.factor or width % self.factor:
            raise ValueError(
                f"depth factor {self.factor} must divide the camera's {width} x {height} pixels"
            )
        return (1, height // self.factor, width // self.factor)

    def encode(self, depth: np.ndarray) -> np.ndarray:
        """The stored ``(1, H, W)`` float32 array of an ``(h, w)`` depth image in metres."""
        _, rows, cols = self.shape(*depth.shape)
        blocks = np.asarray(depth, dtype=np.float64).reshape(rows, self.factor, cols, self.factor)
        valid = blocks > 0.0
        count = valid.sum(axis=(1, 3))
        total = np.where(valid, blocks, 0.0).sum(axis=(1, 3))
        mean = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
        return mean.astype(np.float32)[None]


def dataset_features(
    vertices: int, depth_shape: tuple[int, int, int]
) -> dict[str, dict[str, object]]:
    """LeRobot ``features`` of a demonstration dataset for a template of ``vertices`` vertices.

    Args:
        vertices: the template's vertex count ``N``.
        depth_shape: the stored ``(1, H, W)`` depth shape (:meth:`DepthEncoding.shape`).
    """
    depth = {"dtype": "float32", "shape": depth_shape, "names": ["channel", "height", "width"]}
    return {
        DEPTH: depth,
        SEGMENTED_DEPTH: dict(depth),
        STATE: {"dtype": "float32", "shape": (24,), "names": list(STATE_NAMES)},
        MESH: {"dtype": "float32", "shape": (vertices, 3), "names": ["vertex", "xyz"]},
        TARGET_ERROR: {
            "dtype": "float32",
            "shape": (vertices, 6),
            "names": ["vertex", "target_xyz_error_xyz"],
        },
        ACTION: {"dtype": "float32", "shape": (8,), "names": list(ACTION_NAMES)},
    }
