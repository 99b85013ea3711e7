"""Training across several panels: a folder of datasets, one per panel, batched panel by panel.

A model that serves any panel is trained on the datasets of many panels (``rtff generate-data
--random-panels K`` writes such a folder). Every batch holds samples of one panel, so that the
model's template (:meth:`~perception.gat.model.MeshGAT.use_template`) is that batch's; the
batches of all panels are shuffled together.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import torch
from torch.utils.data import ConcatDataset, Dataset, Sampler

from perception.datasets import MANIFEST, DatasetFormatError


def dataset_roots(path: str | Path) -> list[Path]:
    """The dataset directories of ``path``: itself if it is one, else its sub-folders that are.

    Raises:
        DatasetFormatError: ``path`` is neither a dataset nor a folder of datasets.
    """
    path = Path(path)
    if (path / MANIFEST).is_file():
        return [path]
    roots = sorted(p for p in path.iterdir() if (p / MANIFEST).is_file()) if path.is_dir() else []
    if not roots:
        raise DatasetFormatError(
            f"{path}: neither a dataset (no {MANIFEST}) nor a folder of datasets"
        )
    return roots


class PanelTagged(Dataset):
    """A panel's dataset whose items also say which panel they are of (``panel``: its index)."""

    def __init__(self, dataset: Dataset, panel: int) -> None:
        self.dataset, self.panel = dataset, panel

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        return {**self.dataset[item], "panel": torch.tensor(self.panel)}


def concatenated(datasets: Sequence[Dataset]) -> ConcatDataset:
    """The panels' datasets as one, every item tagged with its panel's index."""
    return ConcatDataset([PanelTagged(d, k) for k, d in enumerate(datasets)])


class PanelBatchSampler(Sampler[list[int]]):
    """Batches of one panel each, over :func:`concatenated` datasets, in a shuffled order.

    Each epoch every panel's items are shuffled and cut into batches (an incomplete last batch
    of a panel is dropped), and the batches of all panels are shuffled together.

    Args:
        lengths: items per panel.
        batch_size: items per batch.
        generator: the shuffling's generator.
    """

    def __init__(self, lengths: Sequence[int], batch_size: int, generator: torch.Generator):
        self.lengths, self.batch_size, self.generator = list(lengths), batch_size, generator
        self.offsets = [sum(self.lengths[:k]) for k in range(len(self.lengths))]

    def __len__(self) -> int:
        return sum(n // self.batch_size for n in self.lengths)

    def __iter__(self) -> Iterator[list[int]]:
        batches = []
        for offset, length in zip(self.offsets, self.lengths, strict=True):
            order = (torch.randperm(length, generator=self.generator) + offset).tolist()
            full = length - length % self.batch_size
            batches += [order[i : i + self.batch_size] for i in range(0, full, self.batch_size)]
        for k in torch.randperm(len(batches), generator=self.generator).tolist():
            yield batches[k]
