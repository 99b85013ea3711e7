import contextlib
import csv
import dataclasses
import functools
import io
import json
import os
import socket
import sys
import time

import pytest

from app.cli import main
from app.evaluation.report import MADE_BY_COLUMNS
from app.executors import (
    ExecutorConfig,
    ExecutorUnavailableError,
    LocalExecutor,
    LocalExecutorConfig,
    RayExecutorConfig,
    executor_config_of,
)
from app.synthetic_data import GenerateDataConfig, generate_data, make_sample
from perception.template import default_template

SAMPLES = ["--samples", "8", "--shard-size", "4", "--test-size", "--no-progress"]
TRIALS = ["--trials", "2", "--estimator", "oracle", "--timeout", "1.5", "--no-progress"]


@pytest.fixture(scope="module")
def ray_instance():
    """One local Ray instance with 2 CPUs for the module; this module's functions travel by value
    (Ray's workers cannot import a test module)."""
    ray = pytest.importorskip("ray", reason="Ray is not installed: pip install 'rtff[cluster]'")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray
    ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    ray.shutdown()


def _quiet_main(argv):
    with contextlib.redirect_stdout(io.StringIO()):
        return main(argv)


def _dataset_files(root):
    """Every file's bytes, the manifest's without ``provenance`` (which run made what, how)."""
    files = {p.name: p.read_bytes() for p in sorted(root.iterdir())}
    manifest = json.loads(files.pop("manifest.json"))
    manifest.pop("provenance")
    return {**files, "manifest.json": json.dumps(manifest, sort_keys=True).encode()}


def _report_files(root):
    """The per-trial JSON and the tables, without what made them (the command line differs)."""
    files = {}
    for path in sorted((root / "trials").iterdir()):
        trial = json.loads(path.read_text())
        trial.pop("made_by")
        files[f"trials/{path.name}"] = trial
    results = json.loads((root / "results.json").read_text())
    for row in results.values():
        row.pop("made_by")
    files["results.json"] = results
    table = (root / "results.md").read_text().splitlines()
    files["results.md"] = [line for line in table if not line.startswith("Made by rtff")]
    with (root / "results.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    files["results.csv"] = [{k: v for k, v in r.items() if k not in MADE_BY_COLUMNS} for r in rows]
    return files


@pytest.fixture(scope="module")
def local_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "data"
    assert _quiet_main(["generate-data", "--out", str(out), *SAMPLES]) == 0
    return out


def _dies_once(marker, index, config, template):
    """make_sample, except that the first attempt at sample 5 kills its worker process."""
    if index == 5 and not os.path.exists(marker):
        with open(marker, "w"):
            pass
        os._exit(1)
    return make_sample(index, config, template)


def _square(shared, item):
    return shared * item * item


def _sleep_unless_first(folder, item):
    """Item 0 returns at once; the others sleep, then leave a file saying they finished."""
    if item > 0:
        time.sleep(30.0)
        (folder / f"finished-{item}").touch()
    return item


def test_the_executor_flags_make_typed_configs():
    assert executor_config_of("local", None, None) == LocalExecutorConfig(workers=1)
    assert executor_config_of("local", 3, None) == LocalExecutorConfig(workers=3)
    assert executor_config_of("ray", None, "auto") == RayExecutorConfig(address="auto")
    assert executor_config_of("ray", 2, None) == RayExecutorConfig(workers=2)
    assert ExecutorConfig.get_choice_class("ray") is RayExecutorConfig
    with pytest.raises(ValueError, match="--ray-address joins a Ray cluster: pass --executor ray"):
        executor_config_of("local", None, "auto")
    with pytest.raises(ValueError, match="workers must be >= 1, got 0"):
        RayExecutorConfig(workers=0)
    with pytest.raises(ValueError, match="max_retries must be >= 0, got -1"):
        RayExecutorConfig(max_retries=-1)
    with pytest.raises(ValueError, match="leave --workers out with --ray-address"):
        executor_config_of("ray", 2, "auto")


def test_a_ray_address_where_nothing_listens_is_one_line(tmp_path, capsys):
    pytest.importorskip("ray", reason="Ray is not installed: pip install 'rtff[cluster]'")
    with socket.socket() as unused:
        unused.bind(("127.0.0.1", 0))
        port = unused.getsockname()[1]  # free once closed: nothing listens there
    argv = ["generate-data", "--out", str(tmp_path / "d"), *SAMPLES, "--executor", "ray"]
    assert main([*argv, "--ray-address", f"127.0.0.1:{port}"]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"rtff: error: --ray-address 127.0.0.1:{port}: nothing answers")
    assert error.count("\n") == 1


@pytest.mark.parametrize("workers", [1, 2])
def test_a_local_executor_hands_back_every_result_with_its_position(workers):
    executor = LocalExecutor(workers, start_method="fork")
    finished = dict(executor.map_unordered(_square, 3, [1, 2, 3, 4, 5]))
    assert finished == {0: 3, 1: 12, 2: 27, 3: 48, 4: 75}
    assert executor.map(_square, 1, [4, 2]) == [16, 4]
    assert list(executor.imap(_square, 1, [3, 1, 2])) == [9, 1, 4]
    assert executor.describe() == {"type": "local", "workers": workers}


def test_without_ray_the_ray_executor_is_one_line_naming_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # what an environment without Ray imports
    with pytest.raises(ExecutorUnavailableError, match=r"pip install 'rtff\[cluster\]'"):
        RayExecutorConfig().build()
    argv = ["generate-data", "--out", str(tmp_path / "d"), *SAMPLES, "--executor", "ray"]
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error.startswith("rtff: error: --executor ray needs Ray") and error.count("\n") == 1
    assert not (tmp_path / "d" / "manifest.json").exists()  # refused before any work


def test_ray_generate_data_equals_the_local_executor_byte_for_byte(
    ray_instance, local_dataset, tmp_path
):
    out = tmp_path / "data"
    assert _quiet_main(["generate-data", "--out", str(out), *SAMPLES, "--executor", "ray"]) == 0
    assert _dataset_files(out) == _dataset_files(local_dataset)
    runs = json.loads((out / "manifest.json").read_text())["provenance"]
    assert runs[-1]["executor"]["type"] == "ray" and runs[-1]["executor"]["cluster_cpus"] == 2


def test_a_killed_worker_is_retried_and_the_dataset_is_complete_and_equal(
    ray_instance, local_dataset, tmp_path
):
    marker = tmp_path / "killed"
    config = dataclasses.replace(GenerateDataConfig.test_size(8), shard_size=4)
    make = functools.partial(_dies_once, str(marker))
    generate_data(
        tmp_path / "data",
        config,
        default_template(n_vertices=60),
        progress=False,
        executor=RayExecutorConfig(),
        make=make,
    )
    assert marker.exists()  # sample 5's first worker died
    assert _dataset_files(tmp_path / "data") == _dataset_files(local_dataset)


def test_without_retries_a_killed_worker_fails_the_run_and_leaves_complete_shards(
    ray_instance, local_dataset, tmp_path
):
    config = dataclasses.replace(GenerateDataConfig.test_size(8), shard_size=4)
    out = tmp_path / "data"
    make = functools.partial(_dies_once, str(tmp_path / "killed"))
    with pytest.raises(ray_instance.exceptions.WorkerCrashedError):
        generate_data(
            out,
            config,
            default_template(n_vertices=60),
            progress=False,
            executor=RayExecutorConfig(max_retries=0),
            make=make,
        )
    shards = sorted(p.name for p in out.iterdir() if p.name.startswith(("shard", ".shard")))
    assert set(shards) <= {"shard-00000.npz"}  # shard 1 holds sample 5: never half-written
    for name in shards:
        assert (out / name).read_bytes() == (local_dataset / name).read_bytes()
    # Re-running resumes: the marker now exists, so sample 5 is made like any other.
    generate_data(out, config, default_template(n_vertices=60), progress=False, make=make)
    assert _dataset_files(out) == _dataset_files(local_dataset)


def test_leaving_a_ray_map_early_cancels_the_outstanding_tasks(ray_instance, tmp_path):
    executor = RayExecutorConfig().build()
    # Two tasks on two CPUs: both run at once, whatever the order Ray starts them in.
    results = executor.map_unordered(_sleep_unless_first, tmp_path, [0, 1])
    assert next(results) == (0, 0)
    results.close()  # what an interrupt in the loop over the results does
    assert len(executor.cancelled) == 1
    for ref in executor.cancelled:
        with pytest.raises(ray_instance.exceptions.TaskCancelledError):
            ray_instance.get(ref)
    assert list(tmp_path.iterdir()) == []  # ended, not run to the end
    executor.close()
    assert ray_instance.is_initialized()  # the module's instance is not this executor's to end


def test_ray_evaluate_equals_the_local_executor_byte_for_byte(ray_instance, tmp_path):
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert _quiet_main(["evaluate", *TRIALS, "--out", str(local)]) == 0
    assert _quiet_main(["evaluate", *TRIALS, "--out", str(on_ray), "--executor", "ray"]) == 0
    expected = _report_files(local)
    assert sorted(expected) == [
        "results.csv",
        "results.json",
        "results.md",
        "trials/full_oracle_estimator_trial00.json",
        "trials/full_oracle_estimator_trial01.json",
    ]
    assert _report_files(on_ray) == expected


DEMOS = [
    "--episodes",
    "2",
    "--estimator",
    "oracle",
    "--timeout",
    "1.5",
    "--set",
    "run.cell.camera.width=160",
    "--set",
    "run.cell.camera.height=120",
    "--no-progress",
]


def _demo_files(root):
    """The dataset's episode data and rtff's episode lines, as bytes."""
    files = {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*.parquet"))}
    return {**files, "rtff_episodes.jsonl": (root / "meta" / "rtff_episodes.jsonl").read_bytes()}


def test_ray_collect_demos_equals_the_local_executor_byte_for_byte(ray_instance, tmp_path):
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert _quiet_main(["collect-demos", "--out", str(local), *DEMOS]) == 0
    assert _quiet_main(["collect-demos", "--out", str(on_ray), *DEMOS, "--executor", "ray"]) == 0
    assert any(name.startswith("data/") for name in _demo_files(local))
    assert _demo_files(on_ray) == _demo_files(local)


def test_teleoperated_demonstrations_are_not_sent_to_a_cluster(tmp_path, capsys):
    argv = ["collect-demos", "--teleop", "keyboard", "--out", str(tmp_path / "d"), *DEMOS]
    assert main([*argv, "--executor", "ray"]) == 2
    assert "the operator's episodes run on this machine" in capsys.readouterr().err
