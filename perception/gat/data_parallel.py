"""Where ``rtff train-gat`` runs: this process on one device, or data-parallel through accelerate.

:func:`training_runner` gives the training loop one interface for both: Hugging Face
accelerate's ``Accelerator`` (one process per device under ``accelerate launch``, gradients
averaged across them) or :class:`SingleProcess`, the same calls done plainly in this process.
The loop is written once against that interface, so the two differ only in what accelerate
itself does.
"""

from __future__ import annotations

import os
from typing import Any

import torch


class SingleProcess:
    """Training in this process on one device: the Accelerator calls the loop makes, plainly.

    Args:
        device: where the model and the batches go.
    """

    is_main_process = True
    is_local_main_process = True
    num_processes = 1

    def __init__(self, device: torch.device) -> None:
        self.device = device

    def prepare(self, *objects: Any) -> tuple:
        """The objects as they are (the model is moved to the device by the loop)."""
        return objects

    def backward(self, loss: torch.Tensor) -> None:
        """Back-propagate ``loss``."""
        loss.backward()

    def gather_for_metrics(self, tensor: torch.Tensor) -> torch.Tensor:
        """Every process's values of a per-sample tensor: here, this one's."""
        return tensor

    def reduce(self, tensor: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
        """The mean or sum of a tensor over the processes: here, the tensor."""
        if reduction not in ("mean", "sum"):
            raise ValueError(f"reduction must be mean or sum, got {reduction!r}")
        return tensor

    def unwrap_model(self, model: torch.nn.Module) -> torch.nn.Module:
        """The model itself (there is no wrapper)."""
        return model

    def wait_for_everyone(self) -> None:
        """Nothing to wait for."""


def launched_processes() -> int:
    """How many processes a launcher (``accelerate launch``, torchrun) started for this run."""
    return int(os.environ.get("WORLD_SIZE", "1"))


def is_main_launched_process() -> bool:
    """Whether this is the first (or only) process of the run: the one that reports."""
    return int(os.environ.get("RANK", "0")) == 0


def training_runner(accelerate: bool, device: torch.device):
    """The runner of a training run.

    Args:
        accelerate: run through accelerate's ``Accelerator`` (on the CPU when ``device`` is).
        device: the device of a :class:`SingleProcess` run, and whether accelerate keeps to
            the CPU.

    Raises:
        ValueError: several processes were launched but ``accelerate`` is off (each would
            train alone and overwrite the others' files).
    """
    if accelerate:
        from accelerate import Accelerator

        return Accelerator(cpu=device.type == "cpu")
    if launched_processes() > 1:
        raise ValueError(
            f"train-gat was launched on {launched_processes()} processes: pass --accelerate "
            "so that they train one model together"
        )
    return SingleProcess(device)
