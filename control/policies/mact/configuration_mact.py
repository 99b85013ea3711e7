"""The configuration of MACT, the Mesh Action Chunking Transformer, as a LeRobot policy type.

Importing this module registers two policy types with LeRobot's config registry:

* ``mact`` (:class:`MACTConfig`): the CPU configuration, the default. The depth image is
  resized to 48 x 64 and tapped after ResNet-18's ``layer3`` (a 3 x 4 grid), the template's
  vertices are pooled into 64 mesh tokens, ``d_model`` is 128 and the chunk is 20 actions
  (1 s at 20 Hz): 12 + 64 + 64 + 2 = 142 encoder tokens.
* ``mact_paper`` (:class:`MACTPaperConfig`): the method's layout for a GPU (section IV-B and
  V-B): every vertex is a token (``H'W' + 2N + 2`` tokens), the depth as stored (record it
  at 640 x 480, ``DepthEncoding(factor=1)``) into ResNet-18's ``layer4``, ``d_model`` 512,
  ``N_h`` = 100, learning rate 1e-5.

The ablations are flags: ``use_mesh_tokens=False`` drops the estimated mesh ``V̂`` and the
alignment error ``E_t`` (ablation ii: only the target mesh ``M*`` stays), and
``use_segmented_depth=True`` adds ``D^SEG`` as a second channel of the depth image
(ablation iii is both flags together).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode
from lerobot.optim.optimizers import AdamWConfig

from control.policies.mact.features import (
    ACTION,
    ACTION_NAMES,
    DEPTH,
    MESH,
    SEGMENTED_DEPTH,
    STATE,
    STATE_NAMES,
    TARGET_ERROR,
)

BACKBONE_CHANNELS = {3: 256, 4: 512}
"""ResNet-18's output channels after ``layer3`` and ``layer4``."""

BACKBONE_STRIDE = {3: 16, 4: 32}
"""ResNet-18's total stride after ``layer3`` and ``layer4``."""


@PreTrainedConfig.register_subclass("mact")
@dataclass
class MACTConfig(PreTrainedConfig):
    """MACT's configuration; the defaults are the CPU configuration.

    The observation's depth images and meshes are not normalised by LeRobot's normaliser (its
    per-element statistics of a depth image or a vertex array mean nothing); the network scales
    them with the fixed constants ``table_depth_m`` and ``length_scale_m``. ``observation.state``
    and ``action`` are normalised with the dataset's mean and standard deviation.

    Attributes:
        n_obs_steps: observation steps per prediction; MACT sees the current one only.
        chunk_size: ``N_h``, the number of actions one forward predicts.
        n_action_steps: actions executed per forward when ``temporal_ensemble_coeff`` is None;
            1 with temporal ensembling (one forward per control tick).
        temporal_ensemble_coeff: the exponential weight ``m`` of temporal ensembling (the
            prediction made ``i`` ticks after the oldest one for a step weighs ``exp(-m i)``);
            None executes ``n_action_steps`` of each chunk instead.
        depth_size: the ``(height, width)`` the depth image is resized to inside the network;
            None keeps the stored size.
        backbone_stage: the ResNet-18 stage whose feature map becomes the image tokens (3:
            stride 16, 256 channels; 4: stride 32, 512 channels).
        table_depth_m: the camera's depth of the table top; depth becomes height above it.
        length_scale_m: heights, vertex positions and alignment errors are divided by this.
        mesh_tokens: how many tokens each of ``M* ⊕ E_t`` and ``V̂`` becomes; None gives one
            token per template vertex (the method's layout). Otherwise this many template
            vertices are chosen by farthest-point sampling on the target mesh and every vertex
            is pooled into the token of its nearest chosen vertex, so the whole error is still
            summarised (see :class:`~control.policies.mact.network_mact.MeshTokenizer`).
        use_mesh_tokens: False drops the ``V̂`` and ``E_t`` tokens (ablation ii); the target
            mesh ``M*`` stays.
        use_segmented_depth: True stacks ``D^SEG`` with ``D_t`` as a second image channel.
        d_model: the transformer's width.
        n_heads: attention heads.
        dim_feedforward: the feed-forward width of a transformer layer.
        n_encoder_layers: layers of the transformer encoder.
        n_decoder_layers: layers of the transformer decoder.
        n_vae_encoder_layers: layers of the CVAE encoder.
        latent_dim: the dimension of the style variable ``z``.
        dropout: dropout in the transformer layers.
        kl_weight: the weight of the KL term in the loss (L1 + ``kl_weight`` KL).
        optimizer_lr: AdamW's learning rate.
        optimizer_weight_decay: AdamW's weight decay.
    """

    n_obs_steps: int = 1
    chunk_size: int = 20
    n_action_steps: int = 1
    temporal_ensemble_coeff: float | None = 0.01

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    depth_size: tuple[int, int] | None = (48, 64)
    backbone_stage: int = 3
    table_depth_m: float = 1.0
    length_scale_m: float = 0.1
    mesh_tokens: int | None = 64
    use_mesh_tokens: bool = True
    use_segmented_depth: bool = False

    d_model: int = 128
    n_heads: int = 4
    dim_feedforward: int = 512
    n_encoder_layers: int = 4
    n_decoder_layers: int = 1
    n_vae_encoder_layers: int = 2
    latent_dim: int = 24
    dropout: float = 0.1
    kl_weight: float = 10.0

    optimizer_lr: float = 1e-4
    optimizer_weight_decay: float = 1e-4

    def __post_init__(self) -> None:
        super().__post_init__()
        positive = {
            "chunk_size": self.chunk_size,
            "n_action_steps": self.n_action_steps,
            "d_model": self.d_model,
            "n_heads": self.n_heads,
            "dim_feedforward": self.dim_feedforward,
            "n_encoder_layers": self.n_encoder_layers,
            "n_decoder_layers": self.n_decoder_layers,
            "n_vae_encoder_layers": self.n_vae_encoder_layers,
            "latent_dim": self.latent_dim,
        }
        for key, value in positive.items():
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"policy.{key} must be an integer >= 1, got {value!r}")
        if self.n_obs_steps != 1:
            raise ValueError(
                f"policy.n_obs_steps must be 1 (MACT sees one step), got {self.n_obs_steps}"
            )
        if self.n_action_steps > self.chunk_size:
            raise ValueError(
                f"policy.n_action_steps ({self.n_action_steps}) must not exceed "
                f"policy.chunk_size ({self.chunk_size})"
            )
        if self.temporal_ensemble_coeff is not None and self.n_action_steps != 1:
            raise ValueError(
                "policy.n_action_steps must be 1 with policy.temporal_ensemble_coeff set (temporal "
                f"ensembling runs one forward per tick), got {self.n_action_steps}"
            )
        if self.d_model % self.n_heads:
            raise ValueError(
                f"policy.d_model ({self.d_model}) must be divisible by "
                f"policy.n_heads ({self.n_heads})"
            )
        if self.d_model % 4:
            raise ValueError(
                "policy.d_model must be a multiple of 4 (2-D sinusoidal embedding), "
                f"got {self.d_model}"
            )
        if self.backbone_stage not in BACKBONE_CHANNELS:
            raise ValueError(f"policy.backbone_stage must be 3 or 4, got {self.backbone_stage!r}")
        if self.depth_size is not None:
            if len(self.depth_size) != 2 or min(self.depth_size) < 1:
                raise ValueError(
                    "policy.depth_size must be (height, width) >= 1 or None, "
                    f"got {self.depth_size!r}"
                )
            self.depth_size = (int(self.depth_size[0]), int(self.depth_size[1]))
        if not self.table_depth_m > 0.0:
            raise ValueError(f"policy.table_depth_m must be > 0, got {self.table_depth_m}")
        if not self.length_scale_m > 0.0:
            raise ValueError(f"policy.length_scale_m must be > 0, got {self.length_scale_m}")
        if self.mesh_tokens is not None and not (
            isinstance(self.mesh_tokens, int) and self.mesh_tokens >= 1
        ):
            raise ValueError(
                f"policy.mesh_tokens must be an integer >= 1 or None, got {self.mesh_tokens!r}"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"policy.dropout must be in [0, 1), got {self.dropout}")
        if self.kl_weight < 0.0:
            raise ValueError(f"policy.kl_weight must be >= 0, got {self.kl_weight}")
        if not self.optimizer_lr > 0.0:
            raise ValueError(f"policy.optimizer_lr must be > 0, got {self.optimizer_lr}")

    def get_optimizer_preset(self) -> AdamWConfig:
        """AdamW at ``optimizer_lr`` with ``optimizer_weight_decay``."""
        return AdamWConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay)

    def get_scheduler_preset(self) -> None:
        """A constant learning rate, as ACT's."""
        return None

    def validate_features(self) -> None:
        """Check that the input and output features are those of a MACT demonstration.

        Raises:
            ValueError: naming a missing feature or one with the wrong shape.
        """
        required = [DEPTH, STATE, TARGET_ERROR]
        if self.use_mesh_tokens:
            required.append(MESH)
        if self.use_segmented_depth:
            required.append(SEGMENTED_DEPTH)
        for key in required:
            if key not in self.input_features:
                raise ValueError(
                    f"policy.input_features lacks {key!r}, which MACT needs with "
                    f"use_mesh_tokens={self.use_mesh_tokens} and "
                    f"use_segmented_depth={self.use_segmented_depth}; it has "
                    f"{sorted(self.input_features)}"
                )
        if ACTION not in self.output_features:
            raise ValueError(f"policy.output_features lacks {ACTION!r}")
        depth_shape = tuple(self.input_features[DEPTH].shape)
        if len(depth_shape) != 3 or depth_shape[0] != 1:
            raise ValueError(
                f"policy.input_features[{DEPTH!r}] must be (1, H, W), got {depth_shape}"
            )
        if (
            self.use_segmented_depth
            and tuple(self.input_features[SEGMENTED_DEPTH].shape) != depth_shape
        ):
            raise ValueError(
                f"policy.input_features[{SEGMENTED_DEPTH!r}] must have the depth's shape "
                f"{depth_shape}"
            )
        expected = {
            STATE: (len(STATE_NAMES),),
            TARGET_ERROR: (self.vertices, 6),
            MESH: (self.vertices, 3),
        }
        for key, shape in expected.items():
            if key in required and tuple(self.input_features[key].shape) != shape:
                raise ValueError(
                    f"policy.input_features[{key!r}] must have shape {shape}, "
                    f"got {tuple(self.input_features[key].shape)}"
                )
        if tuple(self.output_features[ACTION].shape) != (len(ACTION_NAMES),):
            raise ValueError(
                f"policy.output_features[{ACTION!r}] must have shape ({len(ACTION_NAMES)},), "
                f"got {tuple(self.output_features[ACTION].shape)}"
            )
        if self.mesh_tokens is not None and self.mesh_tokens > self.vertices:
            raise ValueError(
                f"policy.mesh_tokens ({self.mesh_tokens}) must not exceed the template's "
                f"{self.vertices} vertices"
            )
        image = self.image_grid
        if min(image) < 1:
            raise ValueError(
                f"the depth image {self.depth_shape} is too small for ResNet-18 stage "
                f"{self.backbone_stage} (stride {BACKBONE_STRIDE[self.backbone_stage]})"
            )

    @property
    def vertices(self) -> int:
        """The template's vertex count ``N`` (from ``observation.target_error``)."""
        return int(self.input_features[TARGET_ERROR].shape[0])

    @property
    def kept_vertices(self) -> int:
        """The tokens each mesh input becomes: ``mesh_tokens``, or ``N`` when that is None."""
        return self.vertices if self.mesh_tokens is None else self.mesh_tokens

    @property
    def depth_shape(self) -> tuple[int, int]:
        """The ``(height, width)`` of the depth image the backbone sees."""
        if self.depth_size is not None:
            return self.depth_size
        _, height, width = self.input_features[DEPTH].shape
        return (int(height), int(width))

    @property
    def image_grid(self) -> tuple[int, int]:
        """The ``(H', W')`` of the backbone's feature map."""
        height, width = self.depth_shape
        for _ in range(self.backbone_stage + 1):
            height, width = (height + 1) // 2, (width + 1) // 2
        return (height, width)

    @property
    def encoder_tokens(self) -> int:
        """The transformer encoder's sequence length: ``H'W'`` + mesh tokens + ``m_t`` + ``z``."""
        rows, cols = self.image_grid
        mesh = self.kept_vertices * (2 if self.use_mesh_tokens else 1)
        return rows * cols + mesh + 2

    @property
    def observation_delta_indices(self) -> None:
        """The current observation only."""
        return None

    @property
    def action_delta_indices(self) -> list[int]:
        """The action chunk ``a_{t:t+N_h}``."""
        return list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        """No rewards."""
        return None


@PreTrainedConfig.register_subclass("mact_paper")
@dataclass
class MACTPaperConfig(MACTConfig):
    """The method's MACT (sections IV-B and V-B), for a GPU: all ``2N`` mesh tokens.

    Record the demonstrations with ``DepthEncoding(factor=1)`` for the paper's 640 x 480
    depth input; at the default factor 5 the 96 x 128 stored depth gives a 3 x 4 grid.
    """

    chunk_size: int = 100
    depth_size: tuple[int, int] | None = None
    backbone_stage: int = 4
    mesh_tokens: int | None = None
    d_model: int = 512
    n_heads: int = 8
    dim_feedforward: int = 3200
    n_vae_encoder_layers: int = 4
    optimizer_lr: float = 1e-5
