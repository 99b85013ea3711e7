"""Human-readable checks of a template mesh: a text summary and a labelled PNG picture."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.template import TemplateMesh


def summarise(template: TemplateMesh) -> str:
    """A multi-line summary: counts, quality, area and keypoints of ``template``."""
    width, height = np.ptp(template.vertices[:, :2], axis=0)
    lines = [
        f"template       {template.name}",
        f"vertices       {template.n_vertices}",
        f"faces          {len(template.faces)}",
        f"edges          {len(template.edges)} "
        f"(mean length {1000 * template.mean_edge_length:.1f} mm)",
        f"boundary       {len(template.boundary)} vertices",
        f"min angle      {template.min_angle_deg:.1f} deg",
        f"size           {1000 * width:.1f} mm x {1000 * height:.1f} mm",
        f"area           {template.area:.5f} m^2 "
        f"(outline {template.outline_area:.5f} m^2, "
        f"{100 * (template.area / template.outline_area - 1):+.2f} %)",
        f"keypoints      {len(template.keypoints)}",
    ]
    for name, index in template.keypoints.items():
        x, y, _ = 1000 * template.vertices[index]
        lines.append(f"  {name:<18} vertex {index:>4}  ({x:8.1f}, {y:8.1f}) mm")
    return "\n".join(lines)


def plot_template(template: TemplateMesh, path: str | Path) -> Path:
    """Draw the mesh with its boundary and labelled keypoints to a PNG file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xy = 1000 * template.vertices[:, :2]
    figure, axes = plt.subplots(figsize=(6, 7), dpi=120)
    axes.triplot(xy[:, 0], xy[:, 1], template.faces, color="0.55", linewidth=0.5)
    loop = np.append(template.boundary, template.boundary[0])
    axes.plot(xy[loop, 0], xy[loop, 1], color="tab:blue", linewidth=1.2)
    for name, index in template.keypoints.items():
        axes.plot(*xy[index], "o", color="tab:red", markersize=5)
        axes.annotate(name, xy[index], textcoords="offset points", xytext=(4, 4), fontsize=7)
    axes.set_aspect("equal")
    axes.set_xlabel("x (mm)")
    axes.set_ylabel("y (mm)")
    axes.set_title(
        f"{template.name}: {template.n_vertices} vertices, {len(template.faces)} faces, "
        f"min angle {template.min_angle_deg:.1f}°",
        fontsize=9,
    )
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)
    return path
