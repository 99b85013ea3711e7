"""A PNG contact sheet of a depth–mesh dataset, for a person to look at (``rtff show-data``).

One row per sample: the height image ``D^SIM`` (colour: height above the table), its fabric
mask (occupied pixels), and the true mesh ``M^SIM`` drawn over the image in the same local frame
(edges coloured by height, keypoints in red). With ``augment`` the training augmentations of
:func:`perception.datasets.training_augmentation` are applied first (what the network sees).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_contact_sheet(
    root: str | Path,
    png: str | Path,
    count: int = 8,
    split: str = "all",
    augment: bool = False,
    seed: int = 0,
) -> Path:
    """Draw the first ``count`` samples of a split of the dataset in ``root`` to ``png``.

    Args:
        root: the dataset directory.
        png: output file.
        count: number of samples (rows).
        split: ``"train"``, ``"val"``, ``"test"`` or ``"all"``.
        augment: apply the training augmentations (seeded by ``seed``).
        seed: augmentation seed.

    Returns:
        The path of the PNG.

    Raises:
        perception.datasets.DatasetFormatError: ``root`` holds no complete dataset.
        ValueError: the split is empty or ``count < 1``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from perception.datasets import (
        DatasetFormatError,
        DepthMeshDataset,
        read_template,
        training_augmentation,
    )

    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    dataset = DepthMeshDataset(root, split)
    raster = dataset.raster
    transform = training_augmentation(raster) if augment else None
    count = min(count, len(dataset))
    if count < 1:
        raise ValueError(f"split {split!r} of {root} has no samples")
    try:
        edges = read_template(root).edges
    except DatasetFormatError:
        edges = None  # draw the vertices only
    keypoints = dataset.keypoint_indices
    half = raster.extent_m / 2.0
    extent = (-half, half, -half, half)
    figure, axes = plt.subplots(count, 3, figsize=(7.5, 2.5 * count), squeeze=False)
    for row in range(count):
        sample = dataset.sample(row)
        depth, mesh = sample.depth, sample.mesh
        if transform is not None:
            depth, mesh = transform(depth, mesh, np.random.default_rng([seed, sample.index]))
        left, middle, right = axes[row]
        shown = np.ma.masked_equal(depth, 0.0)
        left.imshow(shown, cmap="viridis", vmin=0.0, vmax=1.0, extent=extent)
        left.set_title(f"#{sample.index} D^SIM, {sample.manipulation}", fontsize=8)
        middle.imshow(depth > 0.0, cmap="gray", extent=extent)
        middle.set_title(f"mask, {100 * np.mean(depth > 0):.0f} % of image", fontsize=8)
        right.imshow(depth, cmap="gray", vmin=0.0, vmax=1.0, extent=extent)
        if edges is not None:
            segments = mesh[edges][:, :, :2]
            lines = LineCollection(segments, linewidths=0.4, cmap="cool")
            lines.set_array(mesh[edges][:, :, 2].mean(axis=1))
            lines.set_clim(0.0, raster.max_height_m)
            right.add_collection(lines)
        else:
            right.scatter(mesh[:, 0], mesh[:, 1], s=1.0, c=mesh[:, 2], cmap="autumn")
        right.scatter(mesh[keypoints, 0], mesh[keypoints, 1], s=6.0, c="red")
        right.set_xlim(-half, half)
        right.set_ylim(-half, half)
        right.set_title(f"M^SIM over D^SIM (scale {sample.scale:.2f})", fontsize=8)
        for axis in axes[row]:
            axis.set_xticks([])
            axis.set_yticks([])
    figure.suptitle(f"{Path(root).name}: {len(dataset)} samples ({split})", fontsize=9)
    figure.tight_layout(rect=(0.0, 0.0, 1.0, 0.99))
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(png, dpi=100)
    plt.close(figure)
    return png
