"""MACT as the tree's coarse policy (``coarse.type: mact``).

:class:`MACTCoarseConfig` names a trained MACT in LeRobot's pretrained layout (a directory with
``config.json``, ``model.safetensors`` and the policy's pre- and post-processors, as ``rtff
train-mact`` and ``lerobot-train`` write it). :class:`MACTCoarsePolicy` turns each tick's
observation into a frame with the demonstration recorder's adapter
(:func:`~control.policies.mact.observation.observation_arrays`), runs one forward pass (the
policy's temporal ensembling gives this tick's action) and maps the 8-D action to the dual-arm
command. Importing this module registers the choice without importing torch or LeRobot; the
policy's modules load when a run builds it.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from control.policies.base import CoarseObservation, CoarsePolicyConfig, CoarsePolicyContext
from control.policies.mact.features import DEPTH, MESH, DepthEncoding
from control.policies.mact.observation import command_from_action, observation_arrays
from hardware.interfaces import DualArmCommand
from perception.segmentation import GeometricSegmenter, GeometricSegmenterConfig, Segmenter

if TYPE_CHECKING:
    from control.policies.mact.modeling_mact import MACTPolicy

SHIPPED_MACT_CHECKPOINT = Path(
    str(resources.files("control") / "policies" / "mact" / "checkpoints" / "mact_default")
)
"""The MACT checkpoint of the default panel that the package ships (package data)."""

TRAIN_COMMANDS = (
    "rtff collect-demos --episodes 50 --out data/demos, then "
    "rtff train-mact --data data/demos --out runs/mact"
)
"""What a user runs to make a MACT checkpoint."""


class MACTCheckpointError(ValueError):
    """A MACT checkpoint that is missing, unreadable or made for another panel."""


@CoarsePolicyConfig.register_subclass("mact")
@dataclass(frozen=True)
class MACTCoarseConfig(CoarsePolicyConfig):
    """The MACT coarse policy.

    Attributes:
        checkpoint: directory of a pretrained MACT (LeRobot's layout: ``config.json``,
            ``model.safetensors``, ``policy_preprocessor.json``, ``policy_postprocessor.json``);
            by default the one the package ships.
        device: torch device of the forward pass.
        temporal_ensemble_coeff: override of the checkpoint's temporal-ensembling coefficient
            (None keeps the checkpoint's).
    """

    checkpoint: Path = SHIPPED_MACT_CHECKPOINT
    device: str = "cpu"
    temporal_ensemble_coeff: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "checkpoint", Path(self.checkpoint))
        if self.temporal_ensemble_coeff is not None and not np.isfinite(
            self.temporal_ensemble_coeff
        ):
            raise ValueError(
                f"coarse.temporal_ensemble_coeff must be finite, got {self.temporal_ensemble_coeff}"
            )

    def build(self, context: CoarsePolicyContext) -> MACTCoarsePolicy:
        """Load the checkpoint for the context's panel.

        Raises:
            MACTCheckpointError: the checkpoint is missing or unreadable, or it was trained on
                another template (vertex count).
        """
        policy, preprocessor, postprocessor = load_mact(self.checkpoint, self.device)
        if self.temporal_ensemble_coeff is not None:
            policy.config.temporal_ensemble_coeff = self.temporal_ensemble_coeff
            policy.reset()
        vertices = policy.config.input_features[MESH].shape[0]
        template = context.template
        if vertices != template.n_vertices:
            raise MACTCheckpointError(
                f"MACT checkpoint {self.checkpoint} was trained on a template of {vertices} "
                f"vertices, the panel's has {template.n_vertices}"
            )
        segmenter = None
        if policy.config.use_segmented_depth:
            pads = GeometricSegmenterConfig().with_round_pads(context.pad_radius_m)
            segmenter = GeometricSegmenter(pads)
        return MACTCoarsePolicy(policy, preprocessor, postprocessor, segmenter)


def load_mact(checkpoint: Path, device: str = "cpu") -> tuple[MACTPolicy, object, object]:
    """The policy and its pre- and post-processors from a pretrained directory.

    Raises:
        MACTCheckpointError: the directory is missing or not a readable MACT checkpoint.
    """
    checkpoint = Path(checkpoint)
    if not (checkpoint / "config.json").is_file():
        raise MACTCheckpointError(
            f"no MACT checkpoint at {checkpoint} (a directory with config.json and "
            f"model.safetensors); make one with {TRAIN_COMMANDS}"
        )
    from lerobot.policies.factory import make_pre_post_processors  # torch: only when built

    from control.policies.mact import processor_mact  # noqa: F401  registers MACT's steps
    from control.policies.mact.modeling_mact import MACTPolicy

    try:
        policy = MACTPolicy.from_pretrained(checkpoint)
        policy.config.device = device
        policy.to(device).eval()
        preprocessor, postprocessor = make_pre_post_processors(
            policy.config,
            pretrained_path=str(checkpoint),
            preprocessor_overrides={"device_processor": {"device": device}},
        )
    except (OSError, KeyError, ValueError, TypeError) as error:
        message = f"cannot load the MACT checkpoint {checkpoint}: {error}"
        raise MACTCheckpointError(message) from None
    return policy, preprocessor, postprocessor


class MACTCoarsePolicy:
    """A trained MACT behind the :class:`~control.policies.base.CoarsePolicy` interface.

    Args:
        policy: the LeRobot MACT policy (eval mode).
        preprocessor: its input pipeline (batching, device, normalisation).
        postprocessor: its output pipeline (unnormalisation, to the CPU).
        segmenter: masks the fabric for a policy that reads ``D^SEG`` (None otherwise).
    """

    def __init__(
        self,
        policy: MACTPolicy,
        preprocessor,
        postprocessor,
        segmenter: Segmenter | None = None,
    ) -> None:
        self.policy = policy
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self.segmenter = segmenter
        self._depth_shape = tuple(policy.config.input_features[DEPTH].shape)

    def reset(self) -> None:
        """Drop the action chunks in flight (called when the coarse phase is entered)."""
        self.policy.reset()

    def act(self, observation: CoarseObservation) -> DualArmCommand:
        """One forward pass on this tick's observation; its ensembled action as a command."""
        import torch

        batch = {key: torch.from_numpy(value) for key, value in self.frame(observation).items()}
        with torch.inference_mode():
            action = self.postprocessor(self.policy.select_action(self.preprocessor(batch)))
        return command_from_action(action.reshape(-1).cpu().numpy())

    def frame(self, observation: CoarseObservation) -> dict[str, np.ndarray]:
        """The observation as the arrays of a demonstration frame, at the checkpoint's sizes."""
        _, rows, cols = self._depth_shape
        frame = observation.frame
        if frame is None:
            size, factor = (rows, cols), 1
        else:
            size = (frame.intrinsics.height, frame.intrinsics.width)
            factor = size[0] // rows
            if factor * rows != size[0] or factor * cols != size[1]:
                raise MACTCheckpointError(
                    f"the camera's {size[1]} x {size[0]} depth cannot be block-averaged to the "
                    f"checkpoint's {cols} x {rows}"
                )
        return observation_arrays(observation, DepthEncoding(factor), size, self.segmenter)
