"""Executors: synthetic samples per second, local processes against Ray, and Ray's cost per task.

The default ``rtff generate-data`` sample (562-vertex panel, 640x480 camera, 128x128 images),
one task per sample as ``rtff generate-data`` hands them out, measured in one run for the
local executor (1 and 2 worker processes) and for Ray (a local instance of 1 and 2 CPUs).
Each executor is warmed up first (Ray's workers start and import the project on their first
task), so the rates are those of a long run; Ray's start is timed on its own. Ray's overhead
per task is the round trip of a task that does nothing, one at a time, and the rate of many
such tasks in flight. The load average is printed: the rates are only as good as the
machine was quiet.
"""

import os
import time

import numpy as np

from app.executors import LocalExecutorConfig, RayExecutorConfig
from app.synthetic_data import GenerateDataConfig, make_sample, sample_task
from perception.template import default_template

SAMPLES = 8
REPEATS = 3
NO_OPS = 200


def _no_op(shared, item):
    return item


def _rate(executor, config, template) -> tuple[float, list[float]]:
    """Warm up, then the median samples per second over REPEATS runs of SAMPLES samples."""
    shared = (make_sample, config, template)
    executor.map(sample_task, shared, list(range(1000, 1004)))
    walls = []
    for repeat in range(REPEATS):
        indices = list(range(repeat * SAMPLES, (repeat + 1) * SAMPLES))
        start = time.perf_counter()
        executor.map(sample_task, shared, indices)
        walls.append(time.perf_counter() - start)
    return SAMPLES / float(np.median(walls)), walls


def main() -> None:
    """Print samples per second of each executor and Ray's overhead per task."""
    try:
        import ray
    except ImportError:
        print("Ray is not installed (pip install 'rtff[cluster]'): nothing to compare")
        return
    config = GenerateDataConfig(count=SAMPLES, shard_size=SAMPLES)
    template = default_template()
    make_sample(2000, config, template)  # compile and warm up before any worker forks
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{SAMPLES} default samples x {REPEATS} repeats per executor, medians")
    for workers in (1, 2):
        with LocalExecutorConfig(workers).build(start_method="fork") as executor:
            rate, _ = _rate(executor, config, template)
        print(f"local, {workers} worker(s)        {rate:.2f} samples/s")
    for workers in (1, 2):
        start = time.perf_counter()
        executor = RayExecutorConfig(workers=workers).build()
        started = time.perf_counter() - start
        try:
            rate, _ = _rate(executor, config, template)
            print(
                f"ray, {workers} CPU(s)              {rate:.2f} samples/s "
                f"(ray.init {started:.1f} s, not counted)"
            )
            if workers == 2:
                task = ray.remote(num_cpus=1)(_no_op)
                ray.get([task.remote(None, i) for i in range(4)])
                trips = []
                for i in range(NO_OPS):
                    begin = time.perf_counter()
                    ray.get(task.remote(None, i))
                    trips.append(time.perf_counter() - begin)
                begin = time.perf_counter()
                ray.get([task.remote(None, i) for i in range(NO_OPS * 5)])
                in_flight = NO_OPS * 5 / (time.perf_counter() - begin)
                begin = time.perf_counter()
                executor.map(_no_op, None, list(range(NO_OPS * 5)))
                mapped = NO_OPS * 5 / (time.perf_counter() - begin)
                print(
                    f"ray no-op task            round trip median {1e3 * np.median(trips):.2f} ms, "
                    f"{in_flight:.0f} tasks/s in flight, {mapped:.0f} tasks/s through the "
                    "executor's window"
                )
        finally:
            executor.close()
    print(f"load average after:  {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
