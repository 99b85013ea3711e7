"""Checkpoints of :class:`~perception.gat.model.MeshGAT`: safetensors with the config inside.

A checkpoint is one safetensors file: the model's weights and persistent buffers, and metadata
with the format and its version, the model config, the template's identity
(:func:`~perception.gat.model.template_identity`), the identities of the panels it was trained
on and a model card (JSON facts such as metrics and the epoch). A checkpoint trained on one
panel serves that panel; one trained across several panels serves any panel
(:func:`serves_any_panel`). :func:`load_checkpoint` rebuilds the model for a template and raises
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

from perception.gat.model import (
    PERSISTENT_TEMPLATE_BUFFERS,
    MeshGAT,
    MeshGATConfig,
    template_identity,
)
from perception.template import TemplateMesh

CHECKPOINT_FORMAT = "rtff-meshgat"
CHECKPOINT_VERSION = 7
UPGRADABLE_VERSIONS = ("6",)
"""Versions :func:`load_checkpoint` reads too: v6's orientation scorer saw the image alone, and
loads as a v7 scorer whose template channel has zero weights (the same logits)."""
_SCORER_INPUT = "orientation.features.1.weight"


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
    path: str | Path,
    model: MeshGAT,
    card: dict | None = None,
    half: bool = False,
    panels: list[dict] | None = None,
) -> Path:
    """Write the model's weights and buffers as safetensors, with its config in the metadata.

    Args:
        path: the ``.safetensors`` file to write (parent folders are created).
        model: the model.
        card: JSON-serialisable facts stored in the metadata too (metrics, epoch, ...).
        half: store the weights as float16 (half the size; loading restores float32). The
            template's buffers stay float32.
        panels: the template identities of the panels it was trained on (default: the model's
            template alone); more than one makes a checkpoint that serves any panel.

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
        "panels": json.dumps(panels or [model.template_identity]),
        "card": json.dumps(card or {}),
    }
    temporary = path.with_name(f".{path.name}.tmp")
    save_file(tensors, str(temporary), metadata=metadata)
    temporary.replace(path)
    return path


def read_checkpoint_metadata(path: str | Path) -> dict:
    """The metadata of a checkpoint: ``config``, ``template``, ``card`` (dicts) and ``panels``.

    ``panels`` lists the template identities it was trained on (the template alone for a
    checkpoint written before it was stored).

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
    if metadata.get("format") != CHECKPOINT_FORMAT or metadata.get("version") not in (
        str(CHECKPOINT_VERSION),
        *UPGRADABLE_VERSIONS,
    ):
        raise CheckpointError(
            f"checkpoint {path} is not a {CHECKPOINT_FORMAT} v{CHECKPOINT_VERSION} checkpoint "
            f"(format {metadata.get('format')!r}, version {metadata.get('version')!r})"
        )
    try:
        read = {key: json.loads(metadata[key]) for key in ("config", "template", "card")}
        read["panels"] = json.loads(metadata["panels"]) if "panels" in metadata else []
        read["version"] = int(metadata["version"])
    except (KeyError, json.JSONDecodeError) as error:
        raise CheckpointError(f"checkpoint {path} has broken metadata: {error}") from error
    read["panels"] = read["panels"] or [read["template"]]
    return read


def serves_any_panel(metadata: dict) -> bool:
    """Whether a checkpoint (its :func:`read_checkpoint_metadata`) was trained across panels."""
    return len({panel.get("sha1") for panel in metadata["panels"]}) > 1


def load_checkpoint(
    path: str | Path,
    template: TemplateMesh,
    device: str | torch.device = "cpu",
    any_template: bool = False,
) -> tuple[MeshGAT, dict]:
    """Rebuild a model from a checkpoint for ``template``.

    A checkpoint that serves any panel (:func:`serves_any_panel`) is pointed at ``template``
    whatever panel it was saved with; any other must have been trained for ``template``.

    Args:
        path: the checkpoint.
        template: the panel to serve.
        device: where the model goes.
        any_template: point the weights at ``template`` even if the checkpoint was trained
            for one other panel (to start training for a new panel from them).

    Returns:
        ``(model in eval mode, card)``.

    Raises:
        CheckpointError: corrupt file, another format, a model for another template, or weights
            that do not fit the stored config.
    """
    metadata = read_checkpoint_metadata(path)
    expected = template_identity(template)
    retarget = metadata["template"] != expected
    if retarget and not (any_template or serves_any_panel(metadata)):
        raise TemplateMismatchError(path, metadata["template"], expected)
    try:
        config = MeshGATConfig(**metadata["config"])
    except (TypeError, ValueError) as error:
        raise CheckpointError(f"checkpoint {path} has an invalid model config: {error}") from error
    model = MeshGAT(template, config)
    try:
        state = load_file(str(path))
        if metadata["version"] == 6:
            scorer = state[_SCORER_INPUT]
            state[_SCORER_INPUT] = torch.cat([scorer, torch.zeros_like(scorer)], dim=1)
        if retarget:
            own = model.state_dict()
            state.update({name: own[name] for name in PERSISTENT_TEMPLATE_BUFFERS})
        model.load_state_dict(state, strict=True)
    except (SafetensorError, RuntimeError, OSError) as error:
        raise CheckpointError(
            f"checkpoint {path} does not fit its model config: {error}"
        ) from error
    return model.to(device).eval(), metadata["card"]
