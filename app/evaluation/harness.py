"""Run the protocol for a list of variants, in worker processes, reproducibly.

Every trial is a pure function of (variant, trial, seed): the episode runner seeds the world, the
wrinkles and the sensor noise from them, so the results are bit-identical whatever the number of
worker processes. Like the method, a variant stops early when its first five trials all fail
(checked after those five have run, so the rule does not depend on scheduling either).
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

from tqdm import tqdm

from app.config import RunConfig, TargetConfig
from app.config_files import encode
from app.evaluation.variants import Variant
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


def run_variants(
    variants: Iterable[Variant],
    trials: list[Trial],
    seed: int,
    *,
    workers: int = 1,
    record_dir: Path | None = None,
    on_result: Callable[[dict], None] | None = None,
    show_progress: bool = True,
    trial_runner: Callable[[TrialJob], dict] = run_trial,
) -> list[VariantRun]:
    """Run every trial of every variant.

    Args:
        variants: the rows to evaluate.
        trials: the protocol's trials (shared by all variants).
        seed: the evaluation seed.
        workers: worker processes (1 runs in this process).
        record_dir: write a rerun recording per trial there, or None.
        on_result: called with each trial's result as soon as it is known (e.g. to save it).
        show_progress: show a progress bar with the running mean terminal error.
        trial_runner: runs one trial (a module-level function, so workers can import it).

    Returns:
        One :class:`VariantRun` per variant, in order.
    """
    variants = list(variants)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    total = len(variants) * len(trials)
    bar = tqdm(total=total, desc="trials", unit="trial", disable=not show_progress)
    errors: list[float] = []
    pool = (
        ProcessPoolExecutor(
            workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=share_the_cores,
            initargs=(workers,),
        )
        if workers > 1
        else None
    )

    def run_batch(jobs: list[TrialJob]) -> list[dict]:
        results = pool.map(trial_runner, jobs) if pool is not None else map(trial_runner, jobs)
        batch = []
        for result in results:
            batch.append(result)
            errors.append(result["terminal_error_m"])
            bar.update(1)
            mean_mm = 1e3 * sum(errors) / len(errors)
            bar.set_postfix(variant=result["variant"], mean_error=f"{mean_mm:.1f} mm")
            if on_result is not None:
                on_result(result)
        return batch

    runs = []
    try:
        for variant in variants:
            jobs = [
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
            first = run_batch(jobs[:EARLY_STOP_TRIALS])
            stopped = len(jobs) > EARLY_STOP_TRIALS and all(_failed(r) for r in first)
            rest = [] if stopped else run_batch(jobs[EARLY_STOP_TRIALS:])
            if stopped:
                bar.update(len(jobs) - len(first))
            runs.append(VariantRun(variant, first + rest, stopped))
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    return runs


def slug(name: str) -> str:
    """A file-name-safe form of a variant name."""
    keep = "".join(c if c.isalnum() else "_" for c in name.lower())
    return "_".join(part for part in keep.split("_") if part)
