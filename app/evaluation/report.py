"""The evaluation report: Table I as Markdown, CSV and JSON, per-trial JSON and figures.

Layout of ``--out DIR``::

    results.md        one row per variant, in the layout of the method's Table I (rounded)
    results.csv       the same numbers, machine-readable (rounded; errors in mm)
    results.json      {variant: {mean_error_m, std_error_m, mean_iou, std_iou, failures,
                      trials, ..., config, made_by}}, exact, with each variant's resolved config
    trials/<variant>_trialNN.json         one summary per trial, with its resolved config
    plots/<variant>_trialNN.png and .pdf  ‖ē‖ and Φ over time, phases and thresholds
    plots/variants.png and .pdf           every trial of every variant (box and strip plots)

``<variant>`` is the file-name form of the variant's name (``Full (oracle estimator)``:
``full_oracle_estimator``). Failure is the method's rule, ``‖ē_T‖ > 0.05 m``; the IoU statistics
cover non-failures only (as in the method); the terminal-error statistics cover every trial. The
figures are :mod:`app.evaluation.plots`'.
"""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
from pathlib import Path

import numpy as np

from app.config_files import encode
from app.evaluation.harness import VariantRun, slug
from app.evaluation.plots import save_figure, summary_figure, trial_figure
from app.run_episode import FAILURE_ERROR_M
from perception.provenance import describe, made_by

ROUNDED = {
    "mean_error_m": ("mean_error_mm", 1000.0, 1),
    "std_error_m": ("std_error_mm", 1000.0, 1),
    "mean_iou": ("mean_iou", 1.0, 3),
    "std_iou": ("std_iou", 1.0, 3),
    "median_time_to_converge_s": ("median_time_to_converge_s", 1.0, 1),
    "mean_phase_switches": ("mean_phase_switches", 1.0, 1),
    "max_force_n": ("max_force_n", 1.0, 1),
}
"""Row key -> (CSV column, scale, decimals) of the values results.md and results.csv round:
errors in mm to 0.1 mm, IoU to 3 decimals, seconds, phase switches and newtons to 1 decimal."""
ROW_KEYS = (
    "variant",
    "estimator",
    "coarse_policy",
    "trials",
    "failures",
    "mean_error_m",
    "std_error_m",
    "mean_iou",
    "std_iou",
    "converged",
    "median_time_to_converge_s",
    "mean_phase_switches",
    "max_force_n",
    "stopped_early",
    "seeds",
    "config_sha256",
)
"""The keys of a variant's row (:func:`summarise`), in order."""
MADE_BY_COLUMNS = ("rtff_version", "commit", "dirty", "command", "python", "machine")
"""What made the report (:func:`perception.provenance.made_by`), the last columns of the CSV."""
CSV_COLUMNS = (
    *(ROUNDED[key][0] if key in ROUNDED else key for key in ROW_KEYS),
    *MADE_BY_COLUMNS,
)


def summarise(run: VariantRun) -> dict:
    """The row of one variant, exact: error and IoU statistics, failures and the rest."""
    trials = run.trials
    errors = np.array([t["terminal_error_m"] for t in trials], dtype=float)
    ok = [t for t in trials if not t["failed"]]
    ious = np.array([t["iou"] for t in ok], dtype=float)
    times = [t["time_to_converge_s"] for t in trials if t["time_to_converge_s"] is not None]
    config = run.variant.config
    return {
        "variant": run.variant.name,
        "estimator": config.estimator.get_choice_name(type(config.estimator)),
        "coarse_policy": config.coarse.get_choice_name(type(config.coarse)),
        "trials": len(trials),
        "failures": sum(bool(t["failed"]) for t in trials),
        "mean_error_m": float(errors.mean()) if len(errors) else float("nan"),
        "std_error_m": float(errors.std()) if len(errors) else float("nan"),
        "mean_iou": float(ious.mean()) if len(ious) else float("nan"),
        "std_iou": float(ious.std()) if len(ious) else float("nan"),
        "converged": sum(bool(t["converged"]) for t in trials),
        "median_time_to_converge_s": float(np.median(times)) if times else float("nan"),
        "mean_phase_switches": float(np.mean([t["phase_switches"] for t in trials])),
        "max_force_n": float(max(t["max_force_n"] for t in trials)),
        "stopped_early": run.stopped_early,
        "seeds": [t["seed"] for t in trials],
        "config_sha256": config_sha256(config),
    }


def config_sha256(config) -> str:
    """The SHA-256 of a resolved config's canonical JSON: names the config results.json holds."""
    text = json.dumps(encode(config), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _shown(row: dict, key: str, missing: str = "–") -> str:
    """A row's value as results.md and results.csv show it: rounded as :data:`ROUNDED` says.

    Args:
        row: a variant's row (:func:`summarise`).
        key: one of :data:`ROUNDED`.
        missing: what stands for NaN (a statistic over no trials).
    """
    _, scale, digits = ROUNDED[key]
    value = row[key]
    return missing if np.isnan(value) else f"{value * scale:.{digits}f}"


def _csv_row(row: dict, maker: dict) -> dict:
    """A variant's row keyed by :data:`CSV_COLUMNS`, as results.csv shows it.

    The values of :data:`ROUNDED` are rounded, the trials' task seeds space-separated, and what
    made the report fills the last columns.
    """
    shown = {
        "seeds": " ".join(str(seed) for seed in row["seeds"]),
        **{key: _shown(row, key, "") for key in ROUNDED},
    }
    values = [shown.get(key, row[key]) for key in ROW_KEYS]
    values += [maker["version"], *(maker[key] for key in MADE_BY_COLUMNS[1:])]
    return dict(zip(CSV_COLUMNS, values, strict=True))


def _mean_std(row: dict, name: str) -> str:
    mean, std = _shown(row, f"mean_{name}"), _shown(row, f"std_{name}")
    return mean if mean == "–" else f"{mean} ± {std}"


def _seed_text(seeds: list[int]) -> str:
    return ", ".join(str(seed) for seed in seeds) if seeds else "none"


def _json_value(value):
    """NaN (a statistic over no trials) as null, so results.json is valid JSON; else unchanged."""
    return None if isinstance(value, float) and np.isnan(value) else value


def results_markdown(rows: list[dict], title: str, maker: dict | None = None) -> str:
    """Table I: terminal error (mm), IoU (non-failures) and failures per variant.

    Args:
        rows: the variants' rows (:func:`summarise`).
        title: the heading.
        maker: what made the results (:func:`perception.provenance.made_by`), for the footer.
    """
    lines = [
        f"# {title}",
        "",
        "| Variant | Estimator | Coarse policy | ‖ē_T‖ (mm) | IoU | Failures | Converged "
        "| Median time to converge (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        note = " (stopped after 5 failures)" if r["stopped_early"] else ""
        lines.append(
            f"| {r['variant']}{note} | {r['estimator']} | {r['coarse_policy']} "
            f"| {_mean_std(r, 'error_m')} | {_mean_std(r, 'iou')} | {r['failures']}/{r['trials']} "
            f"| {r['converged']}/{r['trials']} | {_shown(r, 'median_time_to_converge_s')} |"
        )
    lines += [
        "",
        f"Failure: ‖ē_T‖ > {FAILURE_ERROR_M:g} m. IoU over non-failures only. Mean ± standard "
        "deviation; results.json has the exact values, plots/variants.png every trial.",
        "",
    ]
    lines += [
        f"- {r['variant']}: trials' task seeds {_seed_text(r['seeds'])}; resolved config in "
        f"results.json, SHA-256 {r['config_sha256'][:16]}"
        for r in rows
    ]
    lines.append("")
    if maker is not None:
        lines += [
            f"Made by rtff {maker['version']}, {describe(maker)}: `{maker['command']}` "
            f"(Python {maker['python']}, {maker['machine']}).",
            "",
        ]
    return "\n".join(lines)


REPORT_ENTRIES = ("results.md", "results.csv", "results.json", "trials", "plots", "recordings")
"""What a report writes into its folder (and :func:`clear_report` removes)."""


def clear_report(out: Path, overwrite: bool = False) -> None:
    """Make ``out`` ready for a new report: refuse an earlier one, or remove it with ``overwrite``.

    Only the report's own files and folders (:data:`REPORT_ENTRIES`) are removed; anything else
    in ``out`` stays.

    Raises:
        ValueError: ``out`` holds an earlier report and ``overwrite`` is false (names what it
            holds).
    """
    found = [name for name in REPORT_ENTRIES if (out / name).exists()]
    if not found:
        return
    if not overwrite:
        raise ValueError(
            f"--out {out}: holds an earlier report ({', '.join(found)}); pass --overwrite to "
            "replace it, or choose another folder"
        )
    for name in found:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()


def write_trial(out: Path, result: dict) -> Path:
    """Write one trial's summary as ``trials/<variant>_trialNN.json``."""
    path = out / "trials" / f"{slug(result['variant'])}_trial{result['trial']:02d}.json"
    result = {**result, "made_by": made_by()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    return path


def write_report(out: Path, runs: list[VariantRun], title: str) -> list[dict]:
    """Write results.md/.csv/.json and the plots for ``runs``; returns the rows (exact values).

    results.md and results.csv round for display (:data:`ROUNDED`); results.json keeps every
    value exact (a statistic over no trials is null there).
    """
    out.mkdir(parents=True, exist_ok=True)
    rows = [summarise(run) for run in runs]
    maker = made_by()
    (out / "results.md").write_text(results_markdown(rows, title, maker))
    with (out / "results.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        writer.writerows(_csv_row(r, maker) for r in rows)
    report = {
        r["variant"]: {
            **{k: _json_value(v) for k, v in r.items() if k != "variant"},
            "config": encode(run.variant.config),
            "made_by": maker,
        }
        for r, run in zip(rows, runs, strict=True)
    }
    (out / "results.json").write_text(json.dumps(report, indent=2) + "\n")
    plots = out / "plots"
    for run in runs:
        for result in run.trials:
            figure = trial_figure(result, run.variant.config.tree)
            save_figure(figure, plots / f"{slug(run.variant.name)}_trial{result['trial']:02d}")
    save_figure(summary_figure(runs), plots / "variants")
    return rows
