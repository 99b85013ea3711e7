"""One episode of a config, as ``rtff run`` runs it, with what the Safety branch saw every tick.

For fault studies (``benchmarks/bench_faults.py``, the fault-episode tests): each tick records
the sim time, ``/safety/fault``, the command sent, and the age of the camera frame and of the
fabric estimate; the end records which pads still press (ground truth) and the estimator's
errors.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import py_trees

from app.assembly import assemble
from app.config import RunConfig
from app.run_episode import EpisodeObserver, EpisodeResult
from app.runtime import run_targets
from behaviors import keys
from hardware.interfaces import DualArmCommand


@dataclass(frozen=True)
class WatchedEpisode:
    """An episode and its ticks.

    Attributes:
        result: the episode's result.
        times: sim time of each tick, s.
        faults: ``/safety/fault`` at each tick ("" while none).
        sent: the command sent at each tick.
        frame_ages: age of the camera frame at each tick, s.
        estimate_ages: age of the fabric estimate at each tick, s.
        pressing: whether the left and right pad still press at the end (ground truth).
        estimator_errors: how often the estimator raised.
        last_estimator_error: the last error it raised, or None.
        wall_s: wall time of the episode, assembly included, s.
    """

    result: EpisodeResult
    times: list[float]
    faults: list[str]
    sent: list[DualArmCommand]
    frame_ages: list[float]
    estimate_ages: list[float]
    pressing: tuple[bool, bool]
    estimator_errors: int
    last_estimator_error: BaseException | None
    wall_s: float

    def detected_after(self, start: float) -> float | None:
        """Sim time from ``start`` to the first tick from then on with a fault, None without.

        A tick a rounding error before ``start`` counts as at it.
        """
        ticks = zip(self.times[self.since(start)], self.faults[self.since(start)], strict=True)
        return next((t - start for t, fault in ticks if fault), None)

    def tick_at(self, time_s: float) -> int:
        """The index of the tick nearest ``time_s``."""
        return min(range(len(self.times)), key=lambda k: abs(self.times[k] - time_s))

    def since(self, start: float) -> slice:
        """The ticks from ``start`` on, give or take 1 ns (to index the per-tick lists)."""
        first = next((k for k, t in enumerate(self.times) if t >= start - 1e-9), len(self.times))
        return slice(first, None)


def watch_episode(config: RunConfig) -> WatchedEpisode:
    """Run the first target of ``config`` for its ``task.timeout_s`` and watch every tick."""
    started = time.perf_counter()
    run = assemble(config)
    try:
        observer = EpisodeObserver(run)
        reader = py_trees.blackboard.Client(name="watched episode")
        keys.register(reader, reads=keys.ALL_KEYS)
        ticks = []

        def on_tick(index: int) -> None:
            observer.on_tick(index)
            now = keys.read(reader, keys.TIME)
            ticks.append(
                (
                    now,
                    keys.read(reader, keys.FAULT),
                    keys.read(reader, keys.SENT),
                    now - keys.read(reader, keys.FRAME).timestamp,
                    keys.read(reader, keys.ESTIMATE_AGE),
                )
            )

        run_targets(
            run.cell,
            run.tree,
            run.target_meshes,
            config.control_period_s,
            config.task.timeout_s,
            on_tick=on_tick,
            on_end=observer.finish,
        )
        left, right = run.cell.world.truth.contact()
        errors = getattr(run.estimates, "errors", 0)
        last_error = getattr(run.estimates, "last_error", None)
    finally:
        run.close()
    times, faults, sent, frame_ages, estimate_ages = (list(c) for c in zip(*ticks, strict=True))
    return WatchedEpisode(
        result=observer.results[0],
        times=times,
        faults=faults,
        sent=sent,
        frame_ages=frame_ages,
        estimate_ages=estimate_ages,
        pressing=(left.pressing, right.pressing),
        estimator_errors=errors,
        last_estimator_error=last_error,
        wall_s=time.perf_counter() - started,
    )
