"""MACT's pre- and post-processors (LeRobot's factory finds them here by name).

The preprocessor renames (nothing by default), adds a batch dimension (to the depth images and
meshes too), moves to the policy's
device and normalises ``observation.state`` and ``action`` with the dataset's mean and standard
deviation. Depth images and meshes pass through raw: the network scales them with fixed
constants (:class:`~control.policies.mact.configuration_mact.MACTConfig`). The postprocessor
unnormalises the predicted action and moves it to the CPU.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DeviceProcessorStep,
    NormalizerProcessorStep,
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    RenameObservationsProcessorStep,
    UnnormalizerProcessorStep,
)
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from lerobot.utils.constants import (
    POLICY_POSTPROCESSOR_DEFAULT_NAME,
    POLICY_PREPROCESSOR_DEFAULT_NAME,
)

from control.policies.mact.configuration_mact import MACTConfig
from control.policies.mact.features import (
    ACTION,
    DEPTH,
    MESH,
    SEGMENTED_DEPTH,
    STATE,
    TARGET_ERROR,
)

NORMALISED = (STATE, ACTION)
"""The features LeRobot's normaliser scales with the dataset's statistics."""

UNBATCHED_DIMENSIONS = {DEPTH: 3, SEGMENTED_DEPTH: 3, MESH: 2, TARGET_ERROR: 2}
"""The dimensions of one frame's depth images and meshes, before a batch dimension."""


@dataclass
@ProcessorStepRegistry.register(name="mact_add_batch_dimension")
class AddMeshDepthBatchDimensionStep(ObservationProcessorStep):
    """Add the batch dimension to one frame's depth images and meshes.

    LeRobot's own batch step covers ``observation.state`` and ``observation.image*`` only.
    """

    def observation(self, observation: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The observation with its unbatched depth and mesh tensors given a batch of one."""
        observation = dict(observation)
        for key, dimensions in UNBATCHED_DIMENSIONS.items():
            value = observation.get(key)
            if isinstance(value, torch.Tensor) and value.dim() == dimensions:
                observation[key] = value.unsqueeze(0)
        return observation

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        """The features, unchanged (a batch dimension is not part of a feature's shape)."""
        return features


def make_mact_pre_post_processors(
    config: MACTConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """MACT's preprocessor and postprocessor.

    Args:
        config: the policy's configuration, its features set.
        dataset_stats: the dataset's statistics; only those of ``observation.state`` and
            ``action`` are kept.

    Returns:
        The preprocessor (observation and action to the policy's batch) and the postprocessor
        (the policy's action to an unnormalised action on the CPU).
    """
    features = {**config.input_features, **config.output_features}
    normalised = {key: features[key] for key in NORMALISED if key in features}
    stats = None
    if dataset_stats is not None:
        stats = {key: dataset_stats[key] for key in NORMALISED if key in dataset_stats}
    input_steps = [
        RenameObservationsProcessorStep(rename_map={}),
        AddBatchDimensionProcessorStep(),
        AddMeshDepthBatchDimensionStep(),
        DeviceProcessorStep(device=config.device),
        NormalizerProcessorStep(
            features=normalised,
            norm_map=config.normalization_mapping,
            stats=stats,
            device=config.device,
            normalize_observation_keys={STATE},
        ),
    ]
    output_steps = [
        UnnormalizerProcessorStep(
            features={ACTION: normalised[ACTION]},
            norm_map=config.normalization_mapping,
            stats=stats,
        ),
        DeviceProcessorStep(device="cpu"),
    ]
    return (
        PolicyProcessorPipeline[dict[str, Any], dict[str, Any]](
            steps=input_steps, name=POLICY_PREPROCESSOR_DEFAULT_NAME
        ),
        PolicyProcessorPipeline[PolicyAction, PolicyAction](
            steps=output_steps,
            name=POLICY_POSTPROCESSOR_DEFAULT_NAME,
            to_transition=policy_action_to_transition,
            to_output=transition_to_policy_action,
        ),
    )


make_mact_paper_pre_post_processors = make_mact_pre_post_processors
"""The ``mact_paper`` type's processors (the factory looks them up by the type's name)."""
