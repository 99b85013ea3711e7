"""The config/runtime redesign changed no result: runs recorded before it, run again."""

import hashlib
import json
from pathlib import Path

import pytest

from app.cli import main

FIXTURE = json.loads((Path(__file__).parent / "fixtures" / "pre_redesign_runs.json").read_text())


def _run(seed: int, tmp_path: Path, *flags: str) -> dict:
    path = tmp_path / f"seed{seed}.json"
    argv = ["run", "--seed", str(seed), "--estimator", "oracle", "--no-record", "--json", str(path)]
    assert main([*argv, *flags]) == 0
    result = json.loads(path.read_text())
    trace = result.pop("trace")
    result.pop("config")
    result["trace_sha256"] = hashlib.sha256(json.dumps(trace, sort_keys=True).encode()).hexdigest()
    return result


def test_the_first_seconds_of_an_episode_are_bit_for_bit_the_pre_redesign_ones(tmp_path):
    assert _run(3, tmp_path, "--timeout", "4") == FIXTURE["short_runs"]["3"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_rtff_run_gives_the_pre_redesign_summary_bit_for_bit(seed, tmp_path):
    assert _run(seed, tmp_path) == FIXTURE["runs"][str(seed)]
