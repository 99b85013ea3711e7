"""Reading the estimator's calls back from an rtff ``.rrd`` recording (rerun's dataframe API).

A recording made with ``recording.frames`` holds every call of the estimator losslessly, in the
layout of :mod:`hardware.recorded.schema`; :class:`RrdFrames` yields them in order as
:class:`~hardware.recorded.records.EstimatorCall` s, a few at a time, so a long recording is not
decoded into memory all at once (rerun loads the file itself into memory).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa

from hardware.interfaces import ArmState, CameraIntrinsics, DualArmState, RgbdFrame
from hardware.recorded import schema
from hardware.recorded.records import EstimatorCall, RecordingError, RunEstimate

CALLS_PER_READ = 16
"""How many calls are decoded from the recording at a time."""
RERECORD = "re-record it with `rtff run --record FILE --record-frames`"


class RrdFrames:
    """The estimator calls of an rtff recording; a :class:`~.records.ReplaySource`.

    Args:
        path: the ``.rrd`` file ``rtff run --record`` wrote with ``recording.frames``.

    Raises:
        RecordingError: the file is missing, not a rerun recording, not an rtff recording, or
            an rtff recording made without ``recording.frames``.
    """

    holds_estimates = True

    def __init__(self, path: str | Path) -> None:
        import rerun.dataframe  # rerun: only when a recording is read

        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"recording {self.path} does not exist")
        try:
            self._recording = rerun.dataframe.load_recording(self.path)
        except Exception as error:  # rerun raises plain exceptions of its own for a bad file
            raise RecordingError(
                f"{self.path} is not a rerun recording (.rrd): {str(error).splitlines()[0]}"
            ) from None
        if self._recording.application_id() != schema.APPLICATION_ID:
            raise RecordingError(
                f"{self.path} is a rerun recording of {self._recording.application_id()!r}, not "
                "an rtff recording"
            )
        context = self._static(schema.CONTEXT)
        if context is None:
            raise RecordingError(
                f"{self.path} holds no estimator inputs (recorded without recording.frames); "
                + RERECORD.replace("FILE", str(self.path))
            )
        version = int(_values(context, schema.CONTEXT, schema.CONTEXT_VERSION)[0])
        if version != schema.SCHEMA_VERSION:
            raise RecordingError(
                f"{self.path} holds estimator inputs in layout {version}; this rtff reads layout "
                f"{schema.SCHEMA_VERSION}: " + RERECORD.replace("FILE", str(self.path))
            )
        self.pad_radius_m = float(_values(context, schema.CONTEXT, schema.CONTEXT_PAD_RADIUS)[0])
        self.seed = int(_values(context, schema.CONTEXT, schema.CONTEXT_SEED)[0])
        config = self._static(schema.CONFIG)
        self.config_text = (
            ""
            if config is None
            else config.column(schema.archetype_column(schema.CONFIG, "TextDocument", "text"))[0]
            .values[0]
            .as_py()
        )
        self.description = "rtff recording"
        self._indices = self._call_indices()

    def __len__(self) -> int:
        return len(self._indices)

    def calls(self) -> Iterator[EstimatorCall]:  # noqa: D102
        target: np.ndarray | None = None
        for start in range(0, len(self._indices), CALLS_PER_READ):
            chunk = self._indices[start : start + CALLS_PER_READ]
            table = (
                self._recording.view(index=schema.CALL_TIMELINE, contents="/estimator/**")
                .filter_range_sequence(chunk[0], chunk[-1])
                .select()
                .read_all()
            )
            for row in range(table.num_rows):
                call, target = _call(table, row, target, self.path)
                yield call

    def _static(self, entity: str) -> pa.Table | None:
        """The static row of ``entity``, None when the recording has none."""
        table = self._recording.view(index=None, contents=f"/{entity}").select().read_all()
        logged = any(name.startswith(f"/{entity}:") for name in table.column_names)
        return table if logged and table.num_rows else None

    def _call_indices(self) -> list[int]:
        view = self._recording.view(index=schema.CALL_TIMELINE, contents=f"/{schema.INPUT}")
        table = view.select(schema.CALL_TIMELINE).read_all()
        return [int(i) for i in table.column(schema.CALL_TIMELINE).to_pylist()]


def _values(table: pa.Table, entity: str, component: str, row: int = 0) -> np.ndarray | None:
    """The values of an ``AnyValues`` field in ``row``, None where it was not logged."""
    name = schema.column(entity, component)
    if name not in table.column_names:
        return None
    cell = table.column(name)[row]
    return None if not cell.is_valid else cell.values.to_numpy(zero_copy_only=False)


def _buffer(table: pa.Table, entity: str, archetype: str, row: int) -> np.ndarray | None:
    """The bytes of an image logged at ``row``, None where none was."""
    name = schema.archetype_column(entity, archetype, "buffer")
    if name not in table.column_names:
        return None
    cell = table.column(name)[row]
    return None if not cell.is_valid else cell.values[0].values.to_numpy(zero_copy_only=False)


def _arms(vector: np.ndarray, timestamps: np.ndarray) -> DualArmState:
    left, right = (
        ArmState.from_vector(vector[k * 12 : (k + 1) * 12], t) for k, t in enumerate(timestamps)
    )
    return DualArmState(left, right)


def _call(
    table: pa.Table, row: int, target: np.ndarray | None, path: Path
) -> tuple[EstimatorCall, np.ndarray]:
    """The call in ``row`` of a read table (``target``: the latest target before it)."""
    index = int(table.column(schema.CALL_TIMELINE)[row].as_py())
    values = {
        name: _values(table, schema.INPUT, name, row)
        for name in (
            schema.INPUT_CALL_TIME,
            schema.INPUT_FRAME_TIMESTAMP,
            schema.INPUT_INTRINSICS,
            schema.INPUT_CAMERA_TO_WORLD,
            schema.INPUT_ARMS,
            schema.INPUT_ARMS_TIMESTAMPS,
        )
    }
    rgb = _buffer(table, schema.RGB, "Image", row)
    depth = _buffer(table, schema.DEPTH, "DepthImage", row)
    if any(v is None for v in values.values()) or rgb is None or depth is None:
        raise RecordingError(f"{path}: estimator call {index} is incomplete (a truncated file?)")
    width, height, fx, fy, cx, cy = values[schema.INPUT_INTRINSICS].tolist()
    intrinsics = CameraIntrinsics(int(width), int(height), fx, fy, cx, cy)
    frame = RgbdFrame(
        rgb=rgb.reshape(intrinsics.height, intrinsics.width, 3),
        depth=depth.view(np.float32).reshape(intrinsics.height, intrinsics.width),
        intrinsics=intrinsics,
        camera_to_world=values[schema.INPUT_CAMERA_TO_WORLD].reshape(4, 4),
        timestamp=float(values[schema.INPUT_FRAME_TIMESTAMP][0]),
    )
    logged_target = _values(table, schema.TARGET, schema.TARGET_VERTICES, row)
    if logged_target is not None:
        target = logged_target.reshape(-1, 3)
    if target is None:
        raise RecordingError(f"{path}: estimator call {index} comes before any target")
    yielded = _values(table, schema.OUTPUT, schema.OUTPUT_YIELDED, row)
    vertices = _values(table, schema.OUTPUT, schema.OUTPUT_VERTICES, row)
    run_estimate = None
    if yielded is not None:
        run_estimate = RunEstimate(vertices.reshape(-1, 3) if bool(yielded[0]) else None)
    call = EstimatorCall(
        index=index,
        time_s=float(values[schema.INPUT_CALL_TIME][0]),
        frame=frame,
        arms=_arms(values[schema.INPUT_ARMS], values[schema.INPUT_ARMS_TIMESTAMPS]),
        target=target,
        run_estimate=run_estimate,
    )
    return call, target
