"""The figures of an evaluation report: one per trial and a summary comparing the variants.

Every figure is saved as a 200 dpi PNG and a PDF beside it (:func:`save_figure`). The threshold
lines come from where the thresholds are defined: the failure and convergence rules of
:mod:`app.run_episode` and the enter thresholds of the variant's guards and safety limits
(:class:`behaviors.config.TreeConfig`), so a ``--set tree.thresholds...`` moves its line too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.axis import Axis
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter, LogFormatter

from app.evaluation.harness import VariantRun
from app.run_episode import CONVERGED_ERROR_M, CONVERGED_IOU, FAILURE_ERROR_M
from behaviors.config import TreeConfig

PNG_DPI = 200
FIGURE_FORMATS = ("png", "pdf")
PHASE_COLOURS = {
    "coarse": "#f4d6a0",
    "handoff": "#b8d8f0",
    "servo": "#bfe3bf",
    "done": "#dddddd",
    "safety": "#f2b6b6",
}
"""The shading of each phase of the tree, in the order of the tree's priorities (reversed)."""
FAILED_COLOUR = "#c0392b"


def _plain_log_ticks(axis: Axis) -> None:
    """Label a log axis 0.1, 1, 10, 100, not in powers of ten (within a decade: 20, 30, 40)."""
    axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    axis.set_minor_formatter(LogFormatter(labelOnlyBase=False))


@dataclass(frozen=True)
class Threshold:
    """A labelled horizontal (or, in the summary, vertical) line.

    Attributes:
        value: where the line is, in the axis' unit.
        label: what it means, with its value and unit.
        colour: its colour.
    """

    value: float
    label: str
    colour: str


def _merged(lines: list[Threshold]) -> list[Threshold]:
    """One line per value: thresholds that coincide share a line and join their labels."""
    merged: dict[float, Threshold] = {}
    for line in lines:
        key = round(line.value, 9)
        if key in merged:
            first = merged[key]
            merged[key] = Threshold(first.value, f"{first.label}\n{line.label}", first.colour)
        else:
            merged[key] = line
    return list(merged.values())


def terminal_error_thresholds() -> list[Threshold]:
    """The lines of a ‖ē_T‖ axis in mm: the failure and convergence rules."""
    failure_mm, converged_mm = FAILURE_ERROR_M * 1000.0, CONVERGED_ERROR_M * 1000.0
    return [
        Threshold(failure_mm, f"failure: ‖ē_T‖ > {failure_mm:g} mm", FAILED_COLOUR),
        Threshold(converged_mm, f"converged: ‖ē_T‖ ≤ {converged_mm:g} mm", "#2e8b57"),
    ]


def error_thresholds(tree: TreeConfig) -> list[Threshold]:
    """The lines of a ‖ē‖ axis in mm: the handoff's alignment guard, failure, convergence."""
    alignment_mm = tree.thresholds.alignment_m.enter * 1000.0
    handoff = Threshold(alignment_mm, f"handoff: ‖ē‖ ≤ {alignment_mm:g} mm", "#1f5fa8")
    return _merged([*terminal_error_thresholds(), handoff])


def flatness_thresholds(tree: TreeConfig) -> list[Threshold]:
    """The line of a Φ axis: the handoff's flatness guard."""
    flat = tree.thresholds.flatness.enter
    return [Threshold(flat, f"handoff: Φ ≥ {flat:g}", "#1f5fa8")]


def iou_thresholds() -> list[Threshold]:
    """The line of an IoU axis: convergence."""
    return [Threshold(CONVERGED_IOU, f"converged: IoU ≥ {CONVERGED_IOU:g}", "#2e8b57")]


def force_thresholds(tree: TreeConfig) -> list[Threshold]:
    """The lines of a pad-force axis in N: the grasp servoing needs, the safety limit."""
    grasp = tree.thresholds.grasp_force_n.enter
    limit = tree.safety.max_force_n
    return [
        Threshold(grasp, f"servoing: $F_z$ ≥ {grasp:g} N", "#1f5fa8"),
        Threshold(limit, f"safety stop: |F| > {limit:g} N", FAILED_COLOUR),
    ]


def phases_in(phases: Sequence[str]) -> list[str]:
    """The phases that occur in a trace, in the order of :data:`PHASE_COLOURS`."""
    seen = set(phases)
    return [p for p in PHASE_COLOURS if p in seen] + sorted(seen - set(PHASE_COLOURS))


def _shade_phases(ax: Axes, time: np.ndarray, phases: Sequence[str]) -> None:
    start = 0
    for k in range(1, len(phases) + 1):
        if k == len(phases) or phases[k] != phases[start]:
            end = time[k] if k < len(time) else time[-1]
            ax.axvspan(time[start], end, color=PHASE_COLOURS.get(phases[start], "#ffffff"), lw=0)
            start = k


def _draw_thresholds(ax: Axes, lines: list[Threshold], vertical: bool = False) -> None:
    draw = ax.axvline if vertical else ax.axhline
    for t in lines:
        draw(t.value, color=t.colour, lw=1.0, ls="--", label=t.label)


def _trial_title(result: dict) -> str:
    """Two lines: variant, trial and outcome; the start and the target."""
    x, y, yaw = result["target"]
    return (
        f"{result['variant']}, trial {result['trial']}: ‖ē_T‖ = "
        f"{result['terminal_error_m'] * 1000:.1f} mm, IoU {result['iou']:.3f}, "
        f"ended by {result['ended_by']}\n"
        f"start: neckline {result['neckline_deg']:g}°, wrinkle seed {result['wrinkle_seed']} "
        f"(‖ē‖ {result['initial_error_m'] * 1000:.1f} mm, Φ {result['initial_flatness']:.3f})"
        f"  →  target: x {x:.3f} m, y {y:.3f} m, yaw {yaw:.1f}°"
    )


def trial_figure(result: dict, tree: TreeConfig) -> Figure:
    """‖ē‖ (log, mm) and Φ over sim time, the phases that occur shaded, the thresholds labelled.

    Args:
        result: one trial's result (:func:`app.evaluation.harness.run_trial`), with its trace.
        tree: the tree config the trial ran with (for the guards' thresholds).
    """
    trace = result["trace"]
    time = np.array(trace["time_s"], dtype=float)
    fig = Figure(figsize=(9.0, 5.0), layout="constrained")
    ax_e, ax_f = fig.subplots(2, 1, sharex=True)
    for ax in (ax_e, ax_f):
        _shade_phases(ax, time, trace["phase"])
    ax_e.plot(time, np.array(trace["mean_error_m"]) * 1000.0, color="k", lw=1.2, label="‖ē‖")
    _draw_thresholds(ax_e, error_thresholds(tree))
    ax_e.set_yscale("log")
    _plain_log_ticks(ax_e.yaxis)
    ax_e.set_ylabel("‖ē‖ (mm, log scale)")
    ax_e.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax_f.plot(time, trace["flatness"], color="k", lw=1.2, label="Φ")
    _draw_thresholds(ax_f, flatness_thresholds(tree))
    ax_f.set_ylabel("flatness Φ")
    ax_f.set_xlabel("sim time (s)")
    if time[-1] > time[0]:
        ax_f.set_xlim(time[0], time[-1])
    handles, labels = ax_f.get_legend_handles_labels()
    phases = phases_in(trace["phase"])
    handles += [Patch(color=PHASE_COLOURS.get(p, "#ffffff")) for p in phases]
    labels += [f"{p} phase" for p in phases]
    ax_f.legend(
        handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False
    )
    fig.suptitle(_trial_title(result), fontsize=9)
    return fig


def _box_and_strip(
    ax: Axes, row: float, values: np.ndarray, failed: np.ndarray, rng: np.random.Generator
) -> None:
    """A horizontal box (quartiles, median, whiskers to the extremes) with every value on it."""
    if len(values) == 0:
        return
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    ax.barh(row, q3 - q1, left=q1, height=0.55, color="#dce6f2", edgecolor="#44546a", lw=0.8)
    ax.vlines(median, row - 0.275, row + 0.275, color="#44546a", lw=2.0)
    ax.hlines(row, values.min(), q1, color="#44546a", lw=0.8)
    ax.hlines(row, q3, values.max(), color="#44546a", lw=0.8)
    jitter = rng.uniform(-0.18, 0.18, len(values))
    ok = ~failed
    ax.scatter(values[ok], row + jitter[ok], s=12, color="k", alpha=0.7, lw=0, zorder=3)
    ax.scatter(
        values[failed], row + jitter[failed], s=24, color=FAILED_COLOUR, marker="x", zorder=3
    )


def _row_label(run: VariantRun) -> str:
    """A variant's name with its failures and convergences, for the summary's rows."""
    trials = run.trials
    failed = sum(bool(t["failed"]) for t in trials)
    converged = sum(bool(t["converged"]) for t in trials)
    note = ", stopped early" if run.stopped_early else ""
    return (
        f"{run.variant.name}\n{failed}/{len(trials)} failed, "
        f"{converged}/{len(trials)} converged{note}"
    )


def summary_figure(runs: list[VariantRun]) -> Figure:
    """Every trial of every variant: ‖ē_T‖ (log), IoU, time to converge and the largest pad force.

    Each variant is one row of box-and-strip plots: the box spans the quartiles with the median
    marked and whiskers to the extremes, and every trial is a point on it (a failed trial a red
    cross), so a few failures among millimetre-level successes stay visible instead of inflating
    a standard deviation. IoU covers every trial here (the table's covers non-failures); the time
    to converge, the trials that have one. The threshold lines are the first variant's config's.

    Args:
        runs: the variants' runs, at least one.
    """
    tree = runs[0].variant.config.tree
    fig = Figure(figsize=(12.0, 1.2 + 0.75 * len(runs)), layout="constrained")
    axes = fig.subplots(1, 4, sharey=True)
    rng = np.random.default_rng(0)
    panels = (
        ("terminal_error_m", 1000.0, "terminal ‖ē_T‖ (mm, log scale)", terminal_error_thresholds()),
        ("iou", 1.0, "IoU", iou_thresholds()),
        ("time_to_converge_s", 1.0, "time to converge (s)", []),
        ("max_force_n", 1.0, "largest pad force (N)", force_thresholds(tree)),
    )
    for ax, (key, scale, xlabel, lines) in zip(axes, panels, strict=True):
        shown = 0
        for k, run in enumerate(runs):
            kept = [t for t in run.trials if t[key] is not None]
            values = np.array([t[key] * scale for t in kept], dtype=float)
            failed = np.array([bool(t["failed"]) for t in kept], dtype=bool)
            _box_and_strip(ax, -k, values, failed, rng)
            shown += len(values)
        if not shown:  # e.g. no trial converged: say so instead of an empty axis
            ax.text(0.5, 0.5, "no trial has one", transform=ax.transAxes, ha="center", va="center")
            ax.set_xticks([])
        _draw_thresholds(ax, lines, vertical=True)
        ax.set_xlabel(xlabel)
        ax.use_sticky_edges = False
        ax.margins(x=0.06)
        ax.grid(axis="x", color="#e5e5e5", lw=0.6)
        ax.set_axisbelow(True)
    axes[0].set_xscale("log")
    _plain_log_ticks(axes[0].xaxis)
    axes[0].set_yticks(
        [-k for k in range(len(runs))], [_row_label(run) for run in runs], fontsize=8
    )
    axes[0].set_ylim(-len(runs) + 0.4, 0.6)
    handles = [
        Patch(facecolor="#dce6f2", edgecolor="#44546a", label="quartiles, median; whiskers: range"),
        Line2D([], [], ls="", marker="o", ms=4, color="k", alpha=0.7, label="one trial"),
        Line2D([], [], ls="", marker="x", ms=5, color=FAILED_COLOUR, label="failed trial"),
    ]
    for ax in axes:
        handles += [h for h in ax.get_lines() if not h.get_label().startswith("_")]
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle("Evaluation summary: every trial of every variant", fontsize=10)
    return fig


def save_figure(fig: Figure, stem: Path) -> list[Path]:
    """Write ``fig`` as ``stem.png`` (200 dpi) and ``stem.pdf``; returns their paths."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(f".{fmt}") for fmt in FIGURE_FORMATS]
    for path in paths:
        fig.savefig(path, dpi=PNG_DPI)
    return paths
