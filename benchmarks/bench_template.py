"""Template meshing and alignment-metric costs, with the footprint strategies compared."""

import shapely

from benchmarks.timing import median_ms
from perception import metrics
from perception.metrics_demo import wrinkled_copy
from perception.template import default_template


def report(label: str, function, repeats: int = 21) -> None:
    print(f"  {label:<40} {median_ms(function, repeats=repeats):9.3f} ms")


def main() -> None:
    print("median of repeated calls")
    report("build default template (562 vertices)", default_template, repeats=5)
    template = default_template()
    faces = template.faces
    target = metrics.target_mesh(template, 0.0, 0.0, 0.3)
    meshes = {
        "flat": metrics.target_mesh(template, 0.02, -0.01, 0.4),
        "wrinkled": wrinkled_copy(template, 0.02, -0.01, 0.4, height_m=0.03, width_m=0.03),
    }
    for label, mesh in meshes.items():
        triangles = shapely.polygons(mesh[faces][:, :, :2])
        report(f"{label}: footprint (outline shortcut)", lambda m=mesh: metrics.footprint(m, faces))
        report(f"{label}: shapely.union_all of triangles", lambda t=triangles: shapely.union_all(t))
        report(f"{label}: projected_iou", lambda m=mesh: metrics.projected_iou(m, target, faces))
    wrinkled = meshes["wrinkled"]
    report("planar_pose_error", lambda: metrics.planar_pose_error(wrinkled, target))
    report("flatness", lambda: metrics.flatness(wrinkled))
    report("mean_alignment_error_norm", lambda: metrics.mean_alignment_error_norm(wrinkled, target))
