"""Synthetic-data generation: seconds per sample (wall and CPU) and disk size per 1,000 samples.

The default ``rtff generate-data`` configuration (562-vertex panel, 640x480 camera, 128x128
images), one process, a few samples into a temporary directory. CPU time is the process's own,
so it stays meaningful on a loaded machine where wall time does not.
"""

import tempfile
import time

import numpy as np

from app.synthetic_data import GenerateDataConfig, generate_data, make_sample
from perception.template import default_template

SAMPLES = 6


def main() -> None:
    """Print the median per-sample wall and CPU time and the size per 1,000 samples."""
    config = GenerateDataConfig(count=SAMPLES, shard_size=SAMPLES)
    template = default_template()
    make_sample(SAMPLES, config, template)  # compile and warm up
    wall, cpu = [], []
    for index in range(SAMPLES):
        start, start_cpu = time.perf_counter(), time.process_time()
        make_sample(index, config, template)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    with tempfile.TemporaryDirectory() as out:
        summary = generate_data(out, config, template, progress=False)
    print(
        f"default sample          median {np.median(wall):.2f} s wall, "
        f"{np.median(cpu):.2f} s CPU ({1.0 / np.median(wall):.2f} samples/s wall)"
    )
    print(f"disk per 1,000 samples  {summary.bytes_per_1000_samples / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
