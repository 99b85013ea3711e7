"""MeshGAT, the graph-attention mesh predictor ``M̂^GAT = G(D^SEG, T)``.

* :mod:`perception.gat.model`: the network (:class:`MeshGAT`, its config and parts) and the
  in-plane geometry it works in (turning images and meshes, a panel's orientation).
* :mod:`perception.gat.checkpoint`: safetensors checkpoints with the config and the template's
  identity inside (:func:`save_checkpoint`, :func:`load_checkpoint`, :class:`CheckpointError`).
* :mod:`perception.gat.losses`: the training loss (eq. 4 to 6 of the method and the
  orientation scorer's); imported from there, not re-exported here.
"""

from perception.gat.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    CheckpointError,
    TemplateMismatchError,
    load_checkpoint,
    read_checkpoint_metadata,
    save_checkpoint,
    serves_any_panel,
)
from perception.gat.model import (
    DepthEncoder,
    GATv2Layer,
    MeshGAT,
    MeshGATConfig,
    OrientationScorer,
    is_flipped,
    neighbour_table,
    rigid_yaw,
    rotate_images,
    template_identity,
    turn_meshes,
    wrap_angle,
)

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "CheckpointError",
    "DepthEncoder",
    "GATv2Layer",
    "MeshGAT",
    "MeshGATConfig",
    "OrientationScorer",
    "TemplateMismatchError",
    "is_flipped",
    "load_checkpoint",
    "neighbour_table",
    "read_checkpoint_metadata",
    "rigid_yaw",
    "rotate_images",
    "save_checkpoint",
    "serves_any_panel",
    "template_identity",
    "turn_meshes",
    "wrap_angle",
]
