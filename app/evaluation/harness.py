"""Run the protocol for a list of variants, in worker processes or on a cluster, reproducibly.

Every trial is a pure function of (variant, trial, seed): the episode runner seeds the world, the
wrinkles and the sensor noise from them, so the results are bit-identical whatever the number of
worker processes or the executor (:mod:`app.executors`). Like the method, a variant stops early
when its first five trials all fail (checked after those five have run, so the rule does not
depend on scheduling either).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

from tqdm import tqdm

from app.config import RunConfig, TargetConfig
from app.config_files import encode
from app.evaluation.variants import Variant
from app.executors import ExecutorConfig, LocalExecutorConfig
from app.task import Trial

EARLY_STOP_TRIALS = 5


@dataclass(frozen=True)
class TrialJob:
    """What one worker needs to run one trial.

    Attributes:
        variant: the evaluated variant.
        trial: the protocol trial.
        seed: the evaluation seed (shared by all variants).
        record_path: where to write a rerun recording, or None.
    """

    variant: Variant
    trial: Trial
    seed: int
    record_path: str | None = None

    def config(self) -> RunConfig:
        """The trial's config: the variant's with the trial's seed, target, start and recording.

        The w/o VS variant runs for the tree's coarse-only duration.
        """
        base, t = self.variant.config, self.trial
        timeout = (
            base.task.timeout_s if base.tree.visual_servo else base.tree.coarse_only_duration_s
        )
        task = replace(
            base.task,
            seed=self.seed * 1000 + t.wrinkle_seed,
            targets=[TargetConfig(t.target.x, t.target.y, t.target.yaw_deg)],
            orientation_deg=t.neckline_deg,
            timeout_s=timeout,
        )
        path = None if self.record_path is None else Path(self.record_path)
        return replace(base, task=task, recording=replace(base.recording, path=path))


@dataclass(frozen=True)
class VariantRun:
    """The trials one variant ran.

    Attributes:
        variant: the variant.
        trials: one result dict per trial run (see :func:`run_trial`), in protocol order.
        stopped_early: whether the early-stop rule ended the variant after five failures.
    """

    variant: Variant
    trials: list[dict]
    stopped_early: bool


def run_trial(job: TrialJob) -> dict:
    """Run one episode; its summary with the trial's identity and resolved config (JSON-ready)."""
    from app.run_episode import run_episode

    config = job.config()
    result = run_episode(config)
    return {
        "variant": job.variant.name,
        "trial": job.trial.index,
        "neckline_deg": job.trial.neckline_deg,
        "wrinkle_seed": job.trial.wrinkle_seed,
        **result.to_json(),
        "config": encode(config),
    }


def _failed(result: dict) -> bool:
    return bool(result["failed"])


def share_the_cores(workers: int) -> None:
    """Worker initialiser: torch takes its share of the cores, not all of them in every worker.

    Otherwise two workers on a 2-core machine would each run the learned estimator's model on
    two torch threads: four threads on two cores.
    """
    import torch

    torch.set_num_threads(max(1, (os.cpu_count() or 1) // workers))


def _trial_task(trial_runner: Callable[[TrialJob], dict], job: TrialJob) -> dict:
    return trial_runner(job)


def run_variants(
    variants: Iterable[Variant],
    trials: list[Trial],
    seed: int,
    *,
    workers: int = 1,
    executor: ExecutorConfig | None = None,
    record_dir: Path | None = None,
    on_result: Callable[[dict], None] | None = None,
    show_progress: bool = True,
    trial_runner: Callable[[TrialJob], dict] = run_trial,
) -> list[VariantRun]:
    """Run every trial of every variant, one task per trial.

    The first five trials of every variant run first, then the rest of the variants that did
    not stop early, so that the early-stop rule never depends on which trials finished first.

    Args:
        variants: the rows to evaluate.
        trials: the protocol's trials (shared by all variants).
        seed: the evaluation seed.
        workers: local worker processes (1 runs in this process) when ``executor`` is None.
        executor: where the trials run (default: ``workers`` local processes). A recording is
            written by the worker that ran the trial, so on a cluster ``record_dir`` must be on
            a filesystem every node shares.
        record_dir: write a rerun recording per trial there, or None.
        on_result: called in this process with each trial's result as soon as it is known
            (e.g. to save it).
        show_progress: show a progress bar with the running mean terminal error.
        trial_runner: runs one trial (a module-level function, so workers can import it).

    Returns:
        One :class:`VariantRun` per variant, in order.
    """
    variants = list(variants)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    executor = executor or LocalExecutorConfig(workers)
    with (
        executor.build(start_method="spawn", worker_setup=share_the_cores) as pool,
        tqdm(
            total=len(variants) * len(trials),
            desc="trials",
            unit="trial",
            disable=not show_progress,
        ) as bar,
    ):
        errors: list[float] = []

        def run_batch(jobs: list[TrialJob]) -> list[dict]:
            results: list[dict] = [{}] * len(jobs)
            for position, result in pool.map_unordered(_trial_task, trial_runner, jobs):
                results[position] = result
                errors.append(result["terminal_error_m"])
                bar.update(1)
                mean_mm = 1e3 * sum(errors) / len(errors)
                bar.set_postfix(variant=result["variant"], mean_error=f"{mean_mm:.1f} mm")
                if on_result is not None:
                    on_result(result)
            return results

        jobs = [_jobs(variant, trials, seed, record_dir) for variant in variants]
        first = _split(
            run_batch([j for js in jobs for j in js[:EARLY_STOP_TRIALS]]), jobs, EARLY_STOP_TRIALS
        )
        stopped = [
            len(js) > EARLY_STOP_TRIALS and all(_failed(r) for r in results)
            for js, results in zip(jobs, first, strict=True)
        ]
        rest_jobs = [
            [] if stop else js[EARLY_STOP_TRIALS:] for js, stop in zip(jobs, stopped, strict=True)
        ]
        rest = _split(run_batch([j for js in rest_jobs for j in js]), rest_jobs, None)
        skipped = [
            len(js) - EARLY_STOP_TRIALS for js, stop in zip(jobs, stopped, strict=True) if stop
        ]
        bar.update(sum(skipped))
    return [
        VariantRun(variant, head + tail, stop)
        for variant, head, tail, stop in zip(variants, first, rest, stopped, strict=True)
    ]


def _jobs(
    variant: Variant, trials: list[Trial], seed: int, record_dir: Path | None
) -> list[TrialJob]:
    return [
        TrialJob(
            variant,
            trial,
            seed,
            None
            if record_dir is None
            else str(record_dir / f"{slug(variant.name)}_trial{trial.index:02d}.rrd"),
        )
        for trial in trials
    ]


def _split(results: list[dict], jobs: list[list[TrialJob]], head: int | None) -> list[list[dict]]:
    """Cut a batch's results back into the variants' lists (their first ``head`` jobs, or all)."""
    sizes = [len(js if head is None else js[:head]) for js in jobs]
    starts = [sum(sizes[:k]) for k in range(len(sizes))]
    return [results[start : start + size] for start, size in zip(starts, sizes, strict=True)]


def slug(name: str) -> str:
    """A file-name-safe form of a variant name."""
    keep = "".join(c if c.isalnum() else "_" for c in name.lower())
    return "_".join(part for part in keep.split("_") if part)
