"""The evaluation report: Table I as Markdown, CSV and JSON, per-trial JSON and plots.

Layout of ``--out DIR``::

    results.md        one row per variant, in the layout of the method's Table I
    results.csv       the same numbers, machine-readable
    results.json      {variant: {mean_error_m, std_error_m, mean_iou, std_iou, failures,
                      trials, ..., config}} with the resolved config of each variant
    trials/<variant>_trialNN.json   one summary per trial, with the trial's resolved config
    plots/<variant>_trialNN.png     ‖ē‖ and Φ over time with the phases shaded
    plots/variants.png              terminal error and failures of every variant

Failure is the method's rule, ``‖ē_T‖ > 0.05 m``; the IoU statistics cover non-failures only (as
in the method); the terminal-error statistics cover every trial.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from app.config_files import encode  # noqa: E402
from app.evaluation.harness import VariantRun, slug  # noqa: E402
from perception.provenance import describe, made_by  # noqa: E402

PHASE_COLOURS = {
    "coarse": "#f4d6a0",
    "handoff": "#b8d8f0",
    "servo": "#bfe3bf",
    "done": "#dddddd",
    "safety": "#f2b6b6",
}
CSV_COLUMNS = (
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
)


def summarise(run: VariantRun) -> dict:
    """The row of one variant: error and IoU statistics, failures and the rest."""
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
    }


def _cell(mean: float, std: float, scale: float, digits: int) -> str:
    if np.isnan(mean):
        return "–"
    return f"{mean * scale:.{digits}f} ± {std * scale:.{digits}f}"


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
        time = (
            "–"
            if np.isnan(r["median_time_to_converge_s"])
            else f"{r['median_time_to_converge_s']:.1f}"
        )
        lines.append(
            f"| {r['variant']}{note} | {r['estimator']} | {r['coarse_policy']} "
            f"| {_cell(r['mean_error_m'], r['std_error_m'], 1000.0, 1)} "
            f"| {_cell(r['mean_iou'], r['std_iou'], 1.0, 3)} | {r['failures']}/{r['trials']} "
            f"| {r['converged']}/{r['trials']} | {time} |"
        )
    lines += [
        "",
        "Failure: ‖ē_T‖ > 0.05 m. IoU over non-failures only. Mean ± standard deviation.",
        "",
    ]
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


def plot_trial(path: Path, result: dict) -> None:
    """‖ē‖ and Φ over sim time with the active phase shaded."""
    trace = result["trace"]
    time = np.array(trace["time_s"], dtype=float)
    fig, (ax_e, ax_f) = plt.subplots(2, 1, figsize=(7, 4), sharex=True)
    for ax in (ax_e, ax_f):
        _shade_phases(ax, time, trace["phase"])
    ax_e.plot(time, np.array(trace["mean_error_m"]) * 1000.0, color="k", lw=1)
    ax_e.axhline(50.0, color="r", lw=0.8, ls="--")
    ax_e.set_ylabel("‖ē‖ (mm)")
    ax_e.set_yscale("log")
    ax_f.plot(time, trace["flatness"], color="k", lw=1)
    ax_f.axhline(0.95, color="b", lw=0.8, ls="--")
    ax_f.set_ylabel("Φ")
    ax_f.set_xlabel("sim time (s)")
    ax_e.set_title(
        f"{result['variant']}, trial {result['trial']}: ‖ē_T‖ = "
        f"{result['terminal_error_m'] * 1000:.1f} mm"
    )
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in PHASE_COLOURS.values()]
    ax_f.legend(handles, PHASE_COLOURS, loc="lower right", fontsize=7, ncol=5)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _shade_phases(ax, time: np.ndarray, phases: list[str]) -> None:
    start = 0
    for k in range(1, len(phases) + 1):
        if k == len(phases) or phases[k] != phases[start]:
            end = time[k] if k < len(time) else time[-1]
            ax.axvspan(time[start], end, color=PHASE_COLOURS.get(phases[start], "#ffffff"), lw=0)
            start = k


def plot_variants(path: Path, rows: list[dict]) -> None:
    """Bar chart of the variants' terminal error (mean ± std) with their failure counts."""
    names = [r["variant"] for r in rows]
    means = [r["mean_error_m"] * 1000.0 for r in rows]
    stds = [r["std_error_m"] * 1000.0 for r in rows]
    fig, ax = plt.subplots(figsize=(max(5, 1.1 * len(rows)), 3.5))
    bars = ax.bar(range(len(rows)), means, yerr=stds, color="#6a9fd4", capsize=3)
    for bar, r in zip(bars, rows, strict=True):
        ax.annotate(
            f"{r['failures']}/{r['trials']} failed",
            (bar.get_x() + bar.get_width() / 2, bar.get_height()),
            ha="center",
            va="bottom",
            fontsize=7,
        )
    ax.set_xticks(range(len(rows)), names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("terminal ‖ē_T‖ (mm)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_report(out: Path, runs: list[VariantRun], title: str) -> list[dict]:
    """Write results.md/.csv/.json and the plots for ``runs``; returns the rows."""
    out.mkdir(parents=True, exist_ok=True)
    rows = [summarise(run) for run in runs]
    maker = made_by()
    (out / "results.md").write_text(results_markdown(rows, title, maker))
    with (out / "results.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    report = {
        r["variant"]: {
            **{k: v for k, v in r.items() if k != "variant"},
            "config": encode(run.variant.config),
            "made_by": maker,
        }
        for r, run in zip(rows, runs, strict=True)
    }
    (out / "results.json").write_text(json.dumps(report, indent=2) + "\n")
    for run in runs:
        for result in run.trials:
            plot_trial(
                out / "plots" / f"{slug(run.variant.name)}_trial{result['trial']:02d}.png", result
            )
    plot_variants(out / "plots" / "variants.png", rows)
    return rows
