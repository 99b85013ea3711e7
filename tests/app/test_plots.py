from dataclasses import replace

import numpy as np
import pytest
from matplotlib.collections import PathCollection
from PIL import Image

from app.config import RunConfig
from app.evaluation.harness import VariantRun
from app.evaluation.plots import (
    error_thresholds,
    phases_in,
    save_figure,
    summary_figure,
    trial_figure,
)
from app.evaluation.variants import Variant
from app.run_episode import CONVERGED_ERROR_M, FAILURE_ERROR_M
from behaviors.config import Hysteresis

TREE = RunConfig().tree


def trial(index: int, error_m: float, phases: list[str], variant: str = "Full (oracle)") -> dict:
    n = len(phases)
    return {
        "variant": variant,
        "trial": index,
        "neckline_deg": 90.0,
        "wrinkle_seed": 7,
        "terminal_error_m": error_m,
        "iou": 0.6 if error_m > FAILURE_ERROR_M else 0.97,
        "failed": error_m > FAILURE_ERROR_M,
        "converged": error_m <= CONVERGED_ERROR_M,
        "time_to_converge_s": 20.0 + index if error_m <= CONVERGED_ERROR_M else None,
        "max_force_n": 4.0,
        "ended_by": "done",
        "initial_error_m": 0.1234,
        "initial_flatness": 0.81,
        "target": [0.05, -0.02, 30.0],
        "trace": {
            "time_s": list(np.linspace(0.0, 10.0, n)),
            "mean_error_m": list(np.geomspace(0.12, max(error_m, 1e-4), n)),
            "flatness": list(np.linspace(0.8, 1.0, n)),
            "phase": phases,
        },
    }


def legend_texts(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_only_the_phases_that_occur_are_shaded_and_listed():
    phases = ["coarse", "coarse", "servo", "coarse", "servo", "done"]
    assert phases_in(phases) == ["coarse", "servo", "done"]
    fig = trial_figure(trial(3, 0.002, phases), TREE)
    error_axis, flatness_axis = fig.axes
    labels = legend_texts(flatness_axis)
    assert [x for x in labels if x.endswith("phase")] == [
        "coarse phase",
        "servo phase",
        "done phase",
    ]
    assert len(flatness_axis.patches) == 5  # one span per stretch of a phase


def test_the_trial_figure_labels_its_thresholds_from_the_config_and_titles_start_and_target():
    fig = trial_figure(trial(3, 0.002, ["coarse", "handoff", "servo"]), TREE)
    error_axis, flatness_axis = fig.axes
    error_labels = legend_texts(error_axis)
    assert "failure: ‖ē_T‖ > 50 mm\nhandoff: ‖ē‖ ≤ 50 mm" in error_labels  # one line at 50 mm
    assert "converged: ‖ē_T‖ ≤ 10 mm" in error_labels
    assert "handoff: Φ ≥ 0.95" in legend_texts(flatness_axis)
    assert error_axis.get_yscale() == "log"
    assert error_axis.get_ylabel() == "‖ē‖ (mm, log scale)"
    assert flatness_axis.get_xlabel() == "sim time (s)"
    title = fig.get_suptitle()
    assert "start: neckline 90°, wrinkle seed 7 (‖ē‖ 123.4 mm, Φ 0.810)" in title
    assert "target: x 0.050 m, y -0.020 m, yaw 30.0°" in title
    assert "Full (oracle), trial 3: ‖ē_T‖ = 2.0 mm" in title

    thresholds = replace(
        TREE.thresholds,
        flatness=Hysteresis(0.97, 0.93, above=True),
        alignment_m=Hysteresis(0.04, 0.06, above=False),
    )
    tree = replace(TREE, thresholds=thresholds)
    assert [t.value for t in error_thresholds(tree)] == [50.0, 10.0, 40.0]
    fig = trial_figure(trial(3, 0.002, ["coarse"]), tree)
    assert "handoff: ‖ē‖ ≤ 40 mm" in legend_texts(fig.axes[0])
    flat_lines = [
        line for line in fig.axes[1].get_lines() if line.get_label().startswith("handoff")
    ]
    assert [line.get_label() for line in flat_lines] == ["handoff: Φ ≥ 0.97"]
    assert flat_lines[0].get_ydata()[0] == pytest.approx(0.97)


def test_the_summary_shows_every_trial_of_every_variant_as_box_and_strip():
    config = RunConfig()
    good = [
        trial(k, 0.001 * (k + 1), ["coarse", "servo"], "Full (oracle estimator)") for k in range(4)
    ]
    mixed = [trial(0, 0.002, ["coarse"], "Full (learned estimator)"), trial(1, 0.168, ["coarse"])]
    runs = [
        VariantRun(Variant("Full (oracle estimator)", config), good, False),
        VariantRun(Variant("Full (learned estimator)", config), mixed, False),
    ]
    fig = summary_figure(runs)
    error_axis = fig.axes[0]
    assert error_axis.get_xscale() == "log"
    assert [t.get_text() for t in error_axis.get_yticklabels()] == [
        "Full (oracle estimator)\n0/4 failed, 4/4 converged",
        "Full (learned estimator)\n1/2 failed, 1/2 converged",
    ]
    points = [c.get_offsets() for c in error_axis.collections if isinstance(c, PathCollection)]
    assert sum(len(p) for p in points) == 6  # every trial, the failure among them
    assert 168.0 in np.concatenate(points)[:, 0]
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"failure: ‖ē_T‖ > 50 mm", "converged: ‖ē_T‖ ≤ 10 mm", "failed trial"} <= set(legend)
    assert "servoing: $F_z$ ≥ 2.5 N" in legend and "converged: IoU ≥ 0.9" in legend


def test_a_summary_panel_without_values_says_so():
    failed = [trial(k, 0.2, ["coarse"], "Full (oracle estimator)") for k in range(2)]
    fig = summary_figure(
        [VariantRun(Variant("Full (oracle estimator)", RunConfig()), failed, False)]
    )
    converge_axis = fig.axes[2]
    assert [t.get_text() for t in converge_axis.texts] == ["no trial has one"]
    assert not fig.axes[0].texts  # the error panel has its values


def test_figures_are_saved_as_200_dpi_png_and_pdf(tmp_path):
    fig = trial_figure(trial(0, 0.002, ["coarse", "done"]), TREE)
    png, pdf = save_figure(fig, tmp_path / "plots" / "full_trial00")
    assert (png.name, pdf.name) == ("full_trial00.png", "full_trial00.pdf")
    with Image.open(png) as image:
        assert image.info["dpi"] == pytest.approx((200, 200), abs=0.01)
        assert image.size == (1800, 1000)
    assert pdf.read_bytes().startswith(b"%PDF")
