"""Where an rtff recording keeps the estimator's inputs and outputs: entity paths and fields.

``rtff run`` with ``recording.frames`` logs every call of the fabric-state estimator, losslessly,
so that the call can be made again offline (:mod:`hardware.recorded.rrd` reads it back). The
writer (:mod:`app.recording`) and the reader share these names. Every per-call entity is logged on
two timelines: :data:`CALL_TIMELINE` (a sequence: the call's index, 0, 1, ...) and
:data:`TIME_TIMELINE` (the call's time, a duration).

=======================  =============================  ==========================================
entity                   logged as                      what
=======================  =============================  ==========================================
``config``               ``TextDocument`` (static)      the resolved run config, YAML
``estimator/context``    ``AnyValues`` (static)         :data:`SCHEMA_VERSION`, pad radius, seed
``estimator/input``      ``AnyValues`` per call         call time, frame timestamp, intrinsics,
                                                        camera-to-world, arm states and their
                                                        timestamps (float64)
``estimator/input/rgb``  ``Image`` per call             the RGB image, uint8, uncompressed
``estimator/input/depth``  ``DepthImage`` per call      the depth, float32 metres (``meter=1``)
``estimator/target``     ``AnyValues``                  the target ``V*`` (float64, flattened),
                                                        on the first call and whenever it changes
``estimator/output``     ``AnyValues`` per call         whether the call yielded an estimate and
                                                        its vertices ``V̂`` (float64, flattened)
=======================  =============================  ==========================================
"""

from __future__ import annotations

APPLICATION_ID = "rtff"
"""The rerun application id of every recording rtff writes."""
SCHEMA_VERSION = 1
"""The version of this layout, stored in ``estimator/context``."""

TIME_TIMELINE = "sim_time"
"""The cell's time (sim time in simulation), a duration timeline."""
CALL_TIMELINE = "estimator_call"
"""The estimator call's index, a sequence timeline."""

CONFIG = "config"

CONTEXT = "estimator/context"
CONTEXT_VERSION = "schema_version"
CONTEXT_PAD_RADIUS = "pad_radius_m"
CONTEXT_SEED = "task_seed"

INPUT = "estimator/input"
INPUT_CALL_TIME = "call_time_s"
INPUT_FRAME_TIMESTAMP = "frame_timestamp_s"
INPUT_INTRINSICS = "intrinsics"
"""``[width, height, fx, fy, cx, cy]``."""
INPUT_CAMERA_TO_WORLD = "camera_to_world"
"""The 4x4 transform, row by row."""
INPUT_ARMS = "arms"
"""The 24-vector of :meth:`hardware.interfaces.DualArmState.as_vector`."""
INPUT_ARMS_TIMESTAMPS = "arms_timestamps_s"
"""``[left, right]`` measurement times of the arm states, s."""
RGB = "estimator/input/rgb"
DEPTH = "estimator/input/depth"

TARGET = "estimator/target"
TARGET_VERTICES = "target_vertices"

OUTPUT = "estimator/output"
OUTPUT_YIELDED = "yielded"
OUTPUT_VERTICES = "estimate_vertices"


def column(entity: str, component: str) -> str:
    """The dataframe column name of an ``AnyValues`` field of ``entity``."""
    return f"/{entity}:{component}"


def archetype_column(entity: str, archetype: str, component: str) -> str:
    """The dataframe column name of an archetype's component (``Image``, ``buffer``)."""
    return f"/{entity}:{archetype}:{component}"
