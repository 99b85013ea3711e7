"""MACT's network: depth backbone, mesh tokens, CVAE encoder and the chunking transformer.

The layout follows section IV-B of the method. The encoder's input sequence is

``[z, m_t, image (H'W'), M* ⊕ E_t (K), V̂ (K)]``

with ``K`` = N (one token per vertex, the paper's layout) or ``mesh_tokens`` pooled tokens.
The decoder's queries are a fixed ``N_h x d_model`` sinusoidal sequence; it cross-attends to
the encoder's output and an MLP maps each of its ``N_h`` outputs to an 8-D action.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F  # noqa: N812
import torchvision
from torch import Tensor, nn

from control.policies.mact.configuration_mact import BACKBONE_CHANNELS, MACTConfig
from control.policies.mact.features import ACTION, DEPTH, MESH, SEGMENTED_DEPTH, STATE, TARGET_ERROR

ACTION_IS_PAD = "action_is_pad"


def sinusoidal_embedding(positions: Tensor, dimension: int) -> Tensor:
    """Sinusoidal embeddings ``(..., dimension)`` of real-valued positions ``(...)``."""
    frequencies = torch.exp(
        torch.arange(0, dimension, 2, dtype=torch.float32) * (-math.log(10000.0) / dimension)
    )
    angles = positions.to(torch.float32)[..., None] * frequencies
    return torch.stack([angles.sin(), angles.cos()], dim=-1).flatten(-2)


def grid_embedding(rows: int, cols: int, dimension: int) -> Tensor:
    """The ``(rows * cols, dimension)`` 2-D sinusoidal embedding of a feature map, row-major.

    Half of the channels encode the row, half the column, each normalised to ``[0, 2π)``.
    """
    row = torch.arange(rows, dtype=torch.float32) * (2 * math.pi / rows)
    col = torch.arange(cols, dtype=torch.float32) * (2 * math.pi / cols)
    row_embedding = sinusoidal_embedding(row, dimension // 2)[:, None].expand(rows, cols, -1)
    col_embedding = sinusoidal_embedding(col, dimension // 2)[None].expand(rows, cols, -1)
    return torch.cat([row_embedding, col_embedding], dim=-1).reshape(rows * cols, dimension)


def farthest_point_clusters(points: Tensor, count: int) -> Tensor:
    """Cluster ``(N, 3)`` points in metres around ``count`` farthest-point samples.

    The samples start at point 0 and each next one is the point farthest from those chosen;
    every point then joins its nearest sample. Distances are Euclidean and rounded to whole
    micrometres, ties going to the lowest index, so a rigidly moved copy of the points (a
    regular grid's exact ties included) gets the same clusters.

    Returns:
        ``(N,)`` int64: the cluster of each point, numbered in sampling order.
    """
    points = points.detach().to(torch.float64)

    def micrometres(distances: Tensor) -> Tensor:
        return torch.round(distances * 1e6)

    chosen = torch.zeros(count, dtype=torch.long)
    nearest = micrometres(torch.linalg.vector_norm(points - points[0], dim=1))
    for index in range(1, count):
        chosen[index] = torch.argmax(nearest)
        distances = torch.linalg.vector_norm(points - points[chosen[index]], dim=1)
        nearest = torch.minimum(nearest, micrometres(distances))
    return micrometres(torch.cdist(points, points[chosen])).argmin(dim=1)


class DepthBackbone(nn.Module):
    """ResNet-18 (no pretrained weights) from a 1- or 2-channel depth image to image tokens.

    Depth ``d`` becomes the height above the table, ``(table_depth_m - d) / length_scale_m``,
    with pixels without a return (0) at table height. The network trains from scratch at small
    batches, so its batch norms are group norms (16 channels a group).
    """

    def __init__(self, config: MACTConfig) -> None:
        super().__init__()
        self.table_depth_m = config.table_depth_m
        self.length_scale_m = config.length_scale_m
        self.size = config.depth_size
        resnet = torchvision.models.resnet18(
            weights=None, norm_layer=lambda channels: nn.GroupNorm(channels // 16, channels)
        )
        channels = 2 if config.use_segmented_depth else 1
        stages = [resnet.layer1, resnet.layer2, resnet.layer3, resnet.layer4]
        self.body = nn.Sequential(
            nn.Conv2d(channels, 64, kernel_size=7, stride=2, padding=3, bias=False),
            resnet.bn1,
            resnet.relu,
            resnet.maxpool,
            *stages[: config.backbone_stage],
        )
        self.projection = nn.Conv2d(BACKBONE_CHANNELS[config.backbone_stage], config.d_model, 1)

    def forward(self, depth: Tensor) -> Tensor:
        """Image tokens ``(B, H'W', d_model)`` of a ``(B, C, H, W)`` depth image in metres."""
        height = torch.where(depth > 0.0, (self.table_depth_m - depth) / self.length_scale_m, 0.0)
        if self.size is not None and tuple(height.shape[-2:]) != self.size:
            height = F.interpolate(height, size=self.size, mode="area")
        features = self.projection(self.body(height))
        return features.flatten(2).transpose(1, 2)


class MeshTokenizer(nn.Module):
    """Per-vertex features ``(B, N, F)`` to ``K`` tokens ``(B, K, d_model)``.

    Each vertex is embedded by ``Linear -> GELU``; the embeddings of a cluster of vertices are
    averaged and linearly projected to one token. With one vertex per cluster (``K = N``) this
    is the paper's per-vertex embedding; with fewer clusters each token summarises its
    vertices' features, errors included, instead of dropping the vertices between samples.
    """

    def __init__(self, features: int, d_model: int, tokens: int) -> None:
        super().__init__()
        self.tokens = tokens
        self.vertex = nn.Sequential(nn.Linear(features, d_model), nn.GELU())
        self.token = nn.Linear(d_model, d_model)

    def forward(self, features: Tensor, clusters: Tensor, cluster_sizes: Tensor) -> Tensor:
        """Tokens of ``features`` pooled by ``clusters`` ``(N,)`` of ``cluster_sizes`` ``(K,)``."""
        embedded = self.vertex(features)
        pooled = embedded.new_zeros(embedded.shape[0], self.tokens, embedded.shape[2])
        pooled = pooled.index_add(1, clusters, embedded) / cluster_sizes.clamp(min=1)[None, :, None]
        return self.token(pooled)


def _encoder(config: MACTConfig, layers: int) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(
        config.d_model,
        config.n_heads,
        config.dim_feedforward,
        config.dropout,
        activation="gelu",
        batch_first=True,
        norm_first=True,
    )
    return nn.TransformerEncoder(
        layer, layers, norm=nn.LayerNorm(config.d_model), enable_nested_tensor=False
    )


class MACTNetwork(nn.Module):
    """The CVAE and the chunking transformer; inputs are raw, except the normalised state.

    The clusters of the mesh tokens are a function of the template: farthest-point sampling on
    the first target mesh ``M*`` the network sees (a flat, rigidly placed template, so every
    ``M*`` gives the same clusters). They are buffers, saved in the checkpoint; ``-1`` means not
    yet chosen.
    """

    def __init__(self, config: MACTConfig) -> None:
        super().__init__()
        self.config = config
        d_model, tokens = config.d_model, config.kept_vertices
        self.backbone = DepthBackbone(config)
        self.target_tokens = MeshTokenizer(6 if config.use_mesh_tokens else 3, d_model, tokens)
        if config.use_mesh_tokens:
            self.mesh_tokens = MeshTokenizer(3, d_model, tokens)
        self.state_token = nn.Linear(config.robot_state_feature.shape[0], d_model)
        self.latent_token = nn.Linear(config.latent_dim, d_model)
        self.encoder = _encoder(config, config.n_encoder_layers)
        decoder_layer = nn.TransformerDecoderLayer(
            d_model,
            config.n_heads,
            config.dim_feedforward,
            config.dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.decoder = nn.TransformerDecoder(
            decoder_layer, config.n_decoder_layers, norm=nn.LayerNorm(d_model)
        )
        action_dim = config.action_feature.shape[0]
        self.action_head = nn.Sequential(
            nn.Linear(d_model, d_model), nn.GELU(), nn.Linear(d_model, action_dim)
        )

        self.vae_cls = nn.Parameter(torch.zeros(1, 1, d_model))
        self.vae_state = nn.Linear(config.robot_state_feature.shape[0], d_model)
        self.vae_action = nn.Linear(action_dim, d_model)
        self.vae_encoder = _encoder(config, config.n_vae_encoder_layers)
        self.vae_latent = nn.Linear(d_model, 2 * config.latent_dim)

        self.token_type = nn.Parameter(torch.zeros(4, d_model))
        chunk = torch.arange(config.chunk_size + 2)
        rows, cols = config.image_grid
        self.register_buffer(
            "image_position", grid_embedding(rows, cols, d_model), persistent=False
        )
        self.register_buffer(
            "vertex_position",
            sinusoidal_embedding(torch.arange(tokens), d_model),
            persistent=False,
        )
        self.register_buffer(
            "vae_position", sinusoidal_embedding(chunk, d_model)[None], persistent=False
        )
        self.register_buffer(
            "queries",
            sinusoidal_embedding(chunk[: config.chunk_size], d_model)[None],
            persistent=False,
        )
        self.register_buffer("clusters", torch.full((config.vertices,), -1, dtype=torch.long))
        self.register_buffer("cluster_sizes", torch.zeros(tokens))
        nn.init.normal_(self.vae_cls, std=0.02)
        nn.init.normal_(self.token_type, std=0.02)

    def choose_clusters(self, target: Tensor) -> None:
        """Set the mesh-token clusters from one ``(N, 3)`` target mesh in metres."""
        if self.config.mesh_tokens is None:
            clusters = torch.arange(self.config.vertices)
        else:
            clusters = farthest_point_clusters(target, self.config.mesh_tokens)
        self.clusters.copy_(clusters)
        self.cluster_sizes.copy_(torch.bincount(clusters, minlength=self.config.kept_vertices))

    def encode_style(self, state: Tensor, actions: Tensor, is_pad: Tensor) -> tuple[Tensor, Tensor]:
        """The CVAE encoder: ``(mu, log σ²)`` of ``z`` from ``m_t`` and the action chunk."""
        batch = state.shape[0]
        sequence = torch.cat(
            [
                self.vae_cls.expand(batch, -1, -1),
                self.vae_state(state)[:, None],
                self.vae_action(actions),
            ],
            dim=1,
        )
        padding = torch.cat([is_pad.new_zeros(batch, 2), is_pad], dim=1)
        cls = self.vae_encoder(sequence + self.vae_position, src_key_padding_mask=padding)[:, 0]
        mu, log_variance = self.vae_latent(cls).chunk(2, dim=-1)
        return mu, log_variance

    def encoder_input(self, batch: dict[str, Tensor], latent: Tensor) -> Tensor:
        """The encoder's ``(B, T, d_model)`` input tokens, positions added."""
        config = self.config
        depth = batch[DEPTH]
        if config.use_segmented_depth:
            depth = torch.cat([depth, batch[SEGMENTED_DEPTH]], dim=1)
        image = self.backbone(depth) + self.image_position
        target_error = batch[TARGET_ERROR] / config.length_scale_m
        if not config.use_mesh_tokens:
            target_error = target_error[..., :3]
        target = self.target_tokens(target_error, self.clusters, self.cluster_sizes)
        parts = [
            (self.latent_token(latent) + self.token_type[0])[:, None],
            (self.state_token(batch[STATE]) + self.token_type[1])[:, None],
            image,
            target + self.vertex_position + self.token_type[2],
        ]
        if config.use_mesh_tokens:
            mesh = self.mesh_tokens(
                batch[MESH] / config.length_scale_m, self.clusters, self.cluster_sizes
            )
            parts.append(mesh + self.vertex_position + self.token_type[3])
        return torch.cat(parts, dim=1)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """Predict an action chunk.

        Args:
            batch: the observation (raw depth and meshes, normalised state); in training mode
                also the normalised ``action`` chunk ``(B, N_h, 8)`` and ``action_is_pad``.

        Returns:
            The ``(B, N_h, 8)`` normalised actions and the CVAE's ``mu`` and ``log σ²`` of
            ``z`` (None outside training, where ``z`` = 0).
        """
        if self.clusters[0] < 0:
            self.choose_clusters(batch[TARGET_ERROR][0, :, :3])
        state = batch[STATE]
        if self.training:
            mu, log_variance = self.encode_style(state, batch[ACTION], batch[ACTION_IS_PAD])
            latent = mu + torch.randn_like(mu) * (0.5 * log_variance).exp()
        else:
            mu = log_variance = None
            latent = state.new_zeros(state.shape[0], self.config.latent_dim)
        memory = self.encoder(self.encoder_input(batch, latent))
        queries = self.queries.expand(state.shape[0], -1, -1)
        return self.action_head(self.decoder(queries, memory)), mu, log_variance
