"""Checkpoints of :class:`~perception.gat.model.MeshGAT`: safetensors with the config inside.

A checkpoint is one safetensors file: the model's weights and persistent buffers, and metadata
with the format and its version, the model config, the template's identity
(:func:`~perception.gat.model.template_identity`) and a model card (JSON facts such as metrics
and the epoch). :func:`load_checkpoint` rebuilds the model for a template and raises
:class:`CheckpointError` with a clear message for a corrupt file, another format, or a model
made for another template or configuration.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from perception.gat.model import MeshGAT, MeshGATConfig, template_identity
from perception.template import TemplateMesh

CHECKPOINT_FORMAT = "rtff-meshgat"
CHECKPOINT_VERSION = 6


class CheckpointError(ValueError):
    """A checkpoint that cannot be read, or that was made for another model or template."""


class TemplateMismatchError(CheckpointError):
    """A checkpoint trained for another panel template than the one asked for.

    Attributes:
        path: the checkpoint.
        trained: the template identity it was trained for (:func:`template_identity`).
        wanted: that of the template asked for.
    """

    def __init__(self, path: str | Path, trained: dict, wanted: dict) -> None:
        self.path, self.trained, self.wanted = Path(path), dict(trained), dict(wanted)
        same_mesh = all(trained.get(k) == wanted.get(k) for k in ("name", "n_vertices", "n_edges"))
        how = " (the same outline at another scale or vertex layout)" if same_mesh else ""
        super().__init__(
            f"checkpoint {self.path.name} was trained for the panel {_panel(trained)}, not for "
            f"{_panel(wanted)}{how}"
        )


def _panel(identity: dict) -> str:
    return f"'{identity.get('name')}' ({identity.get('n_vertices')} vertices)"


def save_checkpoint(
    path: str | Path, model: MeshGAT, card: dict | None = None, half: bool = False
) -> Path:
    """Write the model's weights and buffers as safetensors, with its config in the metadata.

    Args:
        path: the ``.safetensors`` file to write (parent folders are created).
        model: the model.
        card: JSON-serialisable facts stored in the metadata too (metrics, epoch, ...).
        half: store the weights as float16 (half the size; loading restores float32). The
            template's buffers stay float32.

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    if half:
        weights = {name for name, _ in model.named_parameters()}
        tensors = {k: v.half() if k in weights else v for k, v in tensors.items()}
    metadata = {
        "format": CHECKPOINT_FORMAT,
        "version": str(CHECKPOINT_VERSION),
        "config": json.dumps(asdict(model.config)),
        "template": json.dumps(model.template_identity),
        "card": json.dumps(card or {}),
    }
    temporary = path.with_name(f".{path.name}.tmp")
    save_file(tensors, str(temporary), metadata=metadata)
    temporary.replace(path)
    return path


def read_checkpoint_metadata(path: str | Path) -> dict:
    """The metadata of a checkpoint: ``config`` (dict), ``template`` (dict) and ``card`` (dict).

    Raises:
        CheckpointError: missing or unreadable file, or not a MeshGAT checkpoint of this version.
    """
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        with safe_open(str(path), framework="pt") as handle:
            metadata = handle.metadata() or {}
    except (SafetensorError, OSError, ValueError) as error:
        raise CheckpointError(
            f"checkpoint {path} is corrupt or not safetensors: {error}"
        ) from error
    if metadata.get("format") != CHECKPOINT_FORMAT or metadata.get("version") != str(
        CHECKPOINT_VERSION
    ):
        raise CheckpointError(
            f"checkpoint {path} is not a {CHECKPOINT_FORMAT} v{CHECKPOINT_VERSION} checkpoint "
            f"(format {metadata.get('format')!r}, version {metadata.get('version')!r})"
        )
    try:
        return {key: json.loads(metadata[key]) for key in ("config", "template", "card")}
    except (KeyError, json.JSONDecodeError) as error:
        raise CheckpointError(f"checkpoint {path} has broken metadata: {error}") from error


def load_checkpoint(
    path: str | Path, template: TemplateMesh, device: str | torch.device = "cpu"
) -> tuple[MeshGAT, dict]:
    """Rebuild a model from a checkpoint for ``template``.

    Returns:
        ``(model in eval mode, card)``.

    Raises:
        CheckpointError: corrupt file, another format, a model for another template, or weights
            that do not fit the stored config.
    """
    metadata = read_checkpoint_metadata(path)
    expected = template_identity(template)
    if metadata["template"] != expected:
        raise TemplateMismatchError(path, metadata["template"], expected)
    try:
        config = MeshGATConfig(**metadata["config"])
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"checkpoint {path} has an invalid model config: {error}") from error
    model = MeshGAT(template, config)
    try:
        state = load_file(str(path))
        model.load_state_dict(state, strict=True)
    except (SafetensorError, RuntimeError, OSError) as error:
        raise CheckpointError(
            f"checkpoint {path} does not fit its model config: {error}"
        ) from error
    return model.to(device).eval(), metadata["card"]
