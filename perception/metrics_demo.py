"""A self-contained demo of the template and the alignment metrics, no robot needed."""

from __future__ import annotations

import numpy as np

from perception import metrics
from perception.template import TemplateMesh


def wrinkled_copy(
    template: TemplateMesh, x: float, y: float, yaw: float, height_m: float, width_m: float
) -> np.ndarray:
    """The template placed at (x, y, yaw) with one ridge-shaped wrinkle across its middle.

    The ridge runs along the template's x axis; its profile is a Gaussian of the given height and
    width, and the fabric on either side is drawn in so the panel's surface length is preserved.
    """
    local = template.vertices.copy()
    across = np.linspace(0.0, np.abs(local[:, 1]).max(), 2048)
    slope = -height_m * across / width_m**2 * np.exp(-0.5 * (across / width_m) ** 2)
    arc_excess = np.sqrt(1.0 + slope**2) - 1.0
    drawn_in = np.concatenate(
        [[0.0], np.cumsum(0.5 * (arc_excess[1:] + arc_excess[:-1]) * np.diff(across))]
    )
    local[:, 1] -= np.sign(local[:, 1]) * np.interp(np.abs(local[:, 1]), across, drawn_in)
    local[:, 2] = height_m * np.exp(-0.5 * (local[:, 1] / width_m) ** 2)
    return metrics.place_mesh(local, x, y, yaw)


def run_metrics_demo(template: TemplateMesh, seed: int = 0) -> str:
    """Place a random flat target and a wrinkled, offset copy of the panel; report every metric."""
    rng = np.random.default_rng(seed)
    target_pose = (rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05), rng.uniform(-np.pi, np.pi))
    offset = (rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04), np.radians(rng.uniform(-20, 20)))
    target = metrics.target_mesh(template, *target_pose)
    current = wrinkled_copy(
        template,
        target_pose[0] + offset[0],
        target_pose[1] + offset[1],
        target_pose[2] + offset[2],
        height_m=0.03,
        width_m=0.03,
    )
    pose = metrics.planar_pose_error(current, target)
    mean_error = metrics.mean_alignment_error(current, target)
    samples = current[rng.choice(template.n_vertices, 300, replace=False)]
    points = samples + rng.normal(0.0, 0.001, samples.shape)
    rows = [
        f"panel           {template.name}, {template.n_vertices} vertices, {template.area:.4f} m^2",
        f"target pose     x={target_pose[0]:+.3f} m  y={target_pose[1]:+.3f} m  "
        f"yaw={np.degrees(target_pose[2]):+.1f} deg",
        f"applied offset  dx={offset[0]:+.4f} m  dy={offset[1]:+.4f} m  "
        f"dyaw={np.degrees(offset[2]):+.2f} deg, plus a 30 mm wrinkle",
        f"mean error ē    ({mean_error[0]:+.4f}, {mean_error[1]:+.4f}, {mean_error[2]:+.4f}) m",
        f"‖ē‖             {np.linalg.norm(mean_error):.4f} m",
        f"flatness Φ      {metrics.flatness(current):.3f} (tolerance 5 mm)",
        f"pose error      p=({pose.x:+.4f}, {pose.y:+.4f}) m  θ={np.degrees(pose.theta):+.2f} deg",
        f"IoU             {metrics.projected_iou(current, target, template.faces):.3f}",
        f"MVE             {metrics.mean_vertex_error(current, target):.4f} m",
        f"MKE             {metrics.mean_keypoint_error(current, target, template):.4f} m",
        f"one-sided CD    {metrics.one_sided_chamfer(points, current):.4f} m to the current mesh, "
        f"{metrics.one_sided_chamfer(points, target):.4f} m to the target "
        "(300 noisy points sampled on the current panel)",
    ]
    return "\n".join(rows)
