"""``MeshGAT``: the graph-attention mesh predictor ``M̂^GAT = G(D^SEG, T)``.

The model follows TRTM (Wang et al., ICRA 2024) as section IV-A of the method describes it:

1. A depth encoder reads the height image ``D^SEG`` of :mod:`perception.rasterize`: torchvision's
   ResNet-18 layout (its ``BasicBlock``, two blocks per stage, four stages) on one input channel,
   with a configurable base width. Width 64 is torchvision's ResNet-18 (11.2 M weights, 45 MB in
   float32); the default width 16 keeps the layout at a sixteenth of the weights and of the
   FLOPs, which is what trains on a 2-core CPU in an hour and ships as a ~1.5 MB checkpoint.
2. Every template node gets a feature vector: the image's global feature (the encoder's
   stride-32 map flattened, not averaged, so that it keeps where things are: the panel's
   orientation is what the rigid stage below needs most), its rest
   position, its boundary flag, its current position estimate and local features sampled
   bilinearly from the encoder's stride-4, 8 and 16 maps at that estimate.
3. GATv2 attention layers (Brody et al., 2022) pass messages over the template's edges (both
   directions and a self loop per node), with a softmax over each node's incoming edges. They are
   written on plain torch ops over a dense table of each node's senders (one ``index_select``,
   a softmax and a sum along its rows).
4. A rigid stage first turns and shifts the whole template in the table plane by a pose
   regressed from the global feature. Then ``iterations`` rounds (Pixel2Mesh-style) each sample
   the local features where the previous stage put the nodes, pass messages, and decode a
   per-vertex xyz correction with an MLP. The output is the mesh in the image's local frame,
   metres, in the template's vertex order; training supervises every stage.

All of that runs in a *canonical frame*: the image is first turned so that the panel lies at
the template's orientation, and the prediction is turned back. A weight-free search scores
turned template footprints against the image; it is accurate to a few degrees when it is right,
but a wrinkled panel's outline often fits a wrong turn better (for the first checkpoint it was
more than 150° off on 17 % of the test images and 20–150° off on 7 %, each such sample costing
over 20 cm of vertex error). So the search proposes candidates, its best few local maxima each
as found and turned by 180°, and a small learned orientation scorer picks the one whose turned
image shows an upright panel. Turning the input spares the encoder from learning every
orientation from a few thousand samples: it sees upright panels only and spends its capacity on
the wrinkles.

Any template works: its rest positions, edges and boundary flags are buffers of the model, so the
vertex count is never hard-coded, and :meth:`MeshGAT.use_template` points the same weights at
another template (a model trained across many panels serves panels it never saw). Checkpoints
are in :mod:`perception.gat.checkpoint`, the training losses in :mod:`perception.gat.losses`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional
from torchvision.models.resnet import BasicBlock

from perception.template import TemplateMesh


@dataclass(frozen=True)
class MeshGATConfig:
    """Sizes of :class:`MeshGAT` and the image geometry it was made for.

    Attributes:
        image_size: side of the square input image, pixels (128 on a CPU; 256 or 512 on a GPU).
        extent_m: side of the image window in the local frame, metres (that of the
            :class:`~perception.rasterize.RasterConfig` of the images).
        encoder_width: channels of the first ResNet-18 stage (the others double it); 64 is
            torchvision's ResNet-18.
        global_features: width of the projected global image feature per node.
        local_features: width of the projected local image features per node.
        hidden: channels per attention head.
        heads: attention heads per layer (their outputs are concatenated).
        layers: GATv2 layers per round.
        iterations: prediction rounds (local features resampled at the last estimate).
        yaw_hypotheses: orientations of the template tried against the image's footprint to
            propose canonical frames (evenly spaced over 360°); 0 proposes the unturned image
            and its 180° turn.
        negative_slope: slope of the LeakyReLU inside the attention score.
        orientation_width: channels of the first layer of the orientation scorer.
        frame_peaks: local maxima of the footprint search that become candidate frames (each
            also turned by 180°).
    """

    image_size: int = 128
    extent_m: float = 0.8
    encoder_width: int = 16
    global_features: int = 128
    local_features: int = 64
    hidden: int = 16
    heads: int = 4
    layers: int = 3
    iterations: int = 2
    yaw_hypotheses: int = 72
    negative_slope: float = 0.2
    orientation_width: int = 8
    frame_peaks: int = 4

    def __post_init__(self) -> None:
        if self.image_size < 32 or self.image_size % 32:
            raise ValueError(
                f"image_size must be a multiple of 32 and >= 32, got {self.image_size}"
            )
        if not self.extent_m > 0.0:
            raise ValueError(f"extent_m must be > 0, got {self.extent_m}")
        for name in (
            "encoder_width",
            "global_features",
            "local_features",
            "hidden",
            "heads",
            "layers",
            "iterations",
            "orientation_width",
            "frame_peaks",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.yaw_hypotheses < 0:
            raise ValueError(f"yaw_hypotheses must be >= 0, got {self.yaw_hypotheses}")
        if not 0.0 <= self.negative_slope < 1.0:
            raise ValueError(f"negative_slope must lie in [0, 1), got {self.negative_slope}")


PERSISTENT_TEMPLATE_BUFFERS = ("rest", "boundary", "keypoints")
"""The template buffers a checkpoint stores (the template it was last used with)."""


def template_identity(template: TemplateMesh) -> dict:
    """What identifies a template to a checkpoint: name, sizes and a SHA-1 of vertices and edges."""
    digest = hashlib.sha1(np.ascontiguousarray(template.vertices, dtype=np.float64))
    digest.update(np.ascontiguousarray(template.edges, dtype=np.int64))
    return {
        "name": template.name,
        "n_vertices": int(template.n_vertices),
        "n_edges": int(len(template.edges)),
        "sha1": digest.hexdigest(),
    }


def neighbour_table(n_vertices: int, edges: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Who sends each node its attention messages, as a dense padded table.

    Every node hears itself (first) and its neighbours along the edges (ascending).

    Args:
        n_vertices: number of nodes N.
        edges: (E, 2) undirected edges.

    Returns:
        ``(neighbours, padding)``: (N, D) sender indices, D the largest in-degree, and (N, D)
        score offsets, 0 for real senders and -inf for the padding slots (which repeat the node
        itself, so every gathered row is finite).
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    loops = np.arange(n_vertices)
    senders = np.concatenate([loops, edges[:, 0], edges[:, 1]])
    receivers = np.concatenate([loops, edges[:, 1], edges[:, 0]])
    # self loops sort first: their sender is the receiver, ties are broken by "is not a loop"
    order = np.lexsort((senders, senders != receivers, receivers))
    senders, receivers = senders[order], receivers[order]
    degree = np.bincount(receivers, minlength=n_vertices)
    slot = np.arange(len(receivers)) - (np.cumsum(degree) - degree)[receivers]
    neighbours = np.repeat(loops[:, None], degree.max(), axis=1)
    neighbours[receivers, slot] = senders
    padding = np.full(neighbours.shape, -np.inf, dtype=np.float32)
    padding[receivers, slot] = 0.0
    return torch.as_tensor(neighbours), torch.as_tensor(padding)


class GATv2Layer(nn.Module):
    """One GATv2 attention layer over a fixed graph, on batched node features.

    ``e_ij = aᵀ LeakyReLU(W_s x_j + W_t x_i)`` for a message from ``j`` to ``i``; the weights
    ``α_ij`` are a softmax over ``i``'s senders and ``x_i' = Σ_j α_ij W_s x_j + b`` per head,
    the heads concatenated. The graph is a :func:`neighbour_table`: a mesh's degrees are nearly
    uniform, so a dense (N, D) table wastes little and replaces the scatters of an edge list by
    one gather, a softmax and a sum along its rows.

    Args:
        in_features: width of the input node features.
        hidden: channels per head.
        heads: number of heads.
        negative_slope: LeakyReLU slope of the score.
    """

    def __init__(self, in_features: int, hidden: int, heads: int, negative_slope: float) -> None:
        super().__init__()
        self.hidden, self.heads, self.negative_slope = hidden, heads, negative_slope
        self.source = nn.Linear(in_features, hidden * heads, bias=False)
        self.target = nn.Linear(in_features, hidden * heads, bias=False)
        self.attention = nn.Parameter(torch.empty(heads, hidden))
        self.bias = nn.Parameter(torch.zeros(hidden * heads))
        nn.init.xavier_uniform_(self.attention)

    def forward(
        self, x: torch.Tensor, neighbours: torch.Tensor, padding: torch.Tensor
    ) -> torch.Tensor:
        """(B, N, F) node features -> (B, N, heads * hidden), over a :func:`neighbour_table`."""
        batch, n_nodes, _ = x.shape
        degree = neighbours.shape[1]
        per_head = (batch, self.heads, self.hidden)
        # node-major rows (batch and channels along a row): gathering whole rows on dim 0 is
        # about 3x faster than on dim 1 of (B, N, ...)
        from_source = self.source(x).transpose(0, 1).reshape(n_nodes, -1)
        to_target = self.target(x).transpose(0, 1).reshape(n_nodes, 1, *per_head)
        messages = from_source.index_select(0, neighbours.view(-1)).view(n_nodes, degree, *per_head)
        mixed = functional.leaky_relu(messages + to_target, self.negative_slope)
        scores = (mixed * self.attention).sum(-1) + padding.view(n_nodes, degree, 1, 1)
        weights = torch.softmax(scores, dim=1)
        out = (messages * weights.unsqueeze(-1)).sum(1).view(n_nodes, batch, -1)
        return out.transpose(0, 1) + self.bias


def _resnet_stage(in_channels: int, channels: int, stride: int) -> nn.Sequential:
    """Two torchvision ``BasicBlock``s, the first with a projection shortcut when needed."""
    downsample = None
    if stride != 1 or in_channels != channels:
        downsample = nn.Sequential(
            nn.Conv2d(in_channels, channels, 1, stride=stride, bias=False),
            nn.BatchNorm2d(channels),
        )
    return nn.Sequential(
        BasicBlock(in_channels, channels, stride, downsample), BasicBlock(channels, channels)
    )


class DepthEncoder(nn.Module):
    """ResNet-18 layout on one channel: multi-scale maps and a flattened global map.

    Args:
        width: channels of the first stage; stages have ``width * (1, 2, 4, 8)``.
        image_size: side of the input images (the global vector has ``8 width (R / 32)²``
            entries).
    """

    def __init__(self, width: int = 16, image_size: int = 128) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(1, width, kernel_size=7, stride=2, padding=3, bias=False),
            nn.BatchNorm2d(width),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=3, stride=2, padding=1),
        )
        widths = [width, 2 * width, 4 * width, 8 * width]
        self.stages = nn.ModuleList(
            _resnet_stage(c_in, c_out, 1 if k == 0 else 2)
            for k, (c_in, c_out) in enumerate(zip([width, *widths[:-1]], widths, strict=True))
        )
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
        self.local_channels = sum(widths[:3])
        self.global_channels = widths[3] * (image_size // 32) ** 2

    def forward(self, image: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """(B, 1, R, R) -> (stride-4, 8 and 16 maps, (B, C) flattened stride-32 map)."""
        x = self.stem(image)
        maps = []
        for stage in self.stages:
            x = stage(x)
            maps.append(x)
        return maps[:3], x.flatten(1)


def rotate_images(image: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Turn (B, 1, R, R) images about their centres by ``-yaw`` (B,) radians.

    A panel lying at yaw ``θ`` in ``image`` lies at ``θ - yaw`` in the result (x right and y up
    the image, as in :mod:`perception.rasterize`); pixels from outside are 0 (background).
    Nearest-neighbour sampling, as in :func:`perception.datasets.rotate`, so that no height
    mixes with the background.
    """
    yaw = yaw.to(image.dtype)
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero = torch.zeros_like(c)
    # affine_grid maps output to input in normalised (x right, y down) coordinates
    affine = torch.stack([torch.stack([c, s, zero], -1), torch.stack([-s, c, zero], -1)], 1)
    grid = functional.affine_grid(affine, list(image.shape), align_corners=False)
    return functional.grid_sample(
        image, grid, mode="nearest", align_corners=False, padding_mode="zeros"
    )


def turn_meshes(mesh: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Turn (B, N, 3) meshes about the local z axis by ``yaw`` (B,) radians."""
    c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]
    x, y, z = mesh.unbind(-1)
    return torch.stack([c * x - s * y, s * x + c * y, z], dim=-1)


def rigid_yaw(rest: torch.Tensor, mesh: torch.Tensor) -> torch.Tensor:
    """(B,) the in-plane turn that best maps the rest positions (N, 3) onto meshes (B, N, 3).

    The least-squares rotation about z between the centred xy point sets (closed form of the
    2-D Procrustes problem); the orientation a panel is said to lie at.
    """
    a = rest[:, :2] - rest[:, :2].mean(0)
    b = mesh[..., :2] - mesh[..., :2].mean(1, keepdim=True)
    cross = (a[:, 0] * b[..., 1] - a[:, 1] * b[..., 0]).sum(-1)
    dot = (a[:, 0] * b[..., 0] + a[:, 1] * b[..., 1]).sum(-1)
    return torch.atan2(cross, dot)


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-π, π)."""
    return torch.remainder(angle + torch.pi, 2.0 * torch.pi) - torch.pi


def is_flipped(frames: torch.Tensor, true_yaw: torch.Tensor) -> torch.Tensor:
    """Whether each canonical frame lies more than 90° from its panel's true orientation."""
    return wrap_angle(frames - true_yaw).abs() > 0.5 * torch.pi


class OrientationScorer(nn.Module):
    """Scores how upright the panel of a turned image lies (a logit: > 0 upright).

    Four stride-2 convolutions at half resolution on two channels, the turned image and the
    template's upright footprint (so that "upright" is the template's, whichever panel it is),
    and a linear layer over the flattened map (not pooled: which way up a panel lies is a
    question of where its parts are). The last layer starts at zero, so an untrained scorer
    rates every frame alike.

    Args:
        width: channels of the first convolution (doubling per layer).
        image_size: side of the images.
    """

    def __init__(self, width: int = 8, image_size: int = 128) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.AvgPool2d(2)]
        channels = 2
        for k in range(4):
            layers += [
                nn.Conv2d(channels, width * 2**k, 3, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(width * 2**k),
                nn.ReLU(inplace=True),
            ]
            channels = width * 2**k
        self.features = nn.Sequential(*layers, nn.Flatten())
        self.logit = nn.Linear(channels * (image_size // 32) ** 2, 1)
        nn.init.zeros_(self.logit.weight)
        nn.init.zeros_(self.logit.bias)

    def forward(self, image: torch.Tensor, footprint: torch.Tensor) -> torch.Tensor:
        """(B, 1, R, R) turned images and the (R, R) upright footprint -> (B,) logits."""
        template = footprint.to(image.dtype).expand(image.shape[0], 1, -1, -1)
        return self.logit(self.features(torch.cat([image, template], dim=1))).squeeze(-1)


class MeshGAT(nn.Module):
    """``G(D^SEG, T)``: the deformed template mesh from a height image.

    Args:
        template: the template mesh ``T`` whose vertex order and edges the model uses.
        config: sizes and image geometry.
    """

    def __init__(self, template: TemplateMesh, config: MeshGATConfig | None = None) -> None:
        super().__init__()
        self.config = config or MeshGATConfig()
        cfg = self.config
        self._template_buffers: dict[tuple, tuple[dict, dict]] = {}
        identity, buffers = self._buffers_of(template, torch.device("cpu"))
        self.template_identity = identity
        for name, tensor in buffers.items():
            self.register_buffer(name, tensor, persistent=name in PERSISTENT_TEMPLATE_BUFFERS)
        self.encoder = DepthEncoder(cfg.encoder_width, cfg.image_size)
        self.global_projection = nn.Linear(self.encoder.global_channels, cfg.global_features)
        self.local_projection = nn.Linear(self.encoder.local_channels, cfg.local_features)
        self.orientation = OrientationScorer(cfg.orientation_width, cfg.image_size)
        self.pose = nn.Linear(cfg.global_features, 4)
        nn.init.zeros_(self.pose.weight)
        with torch.no_grad():
            self.pose.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0]))
        width = cfg.hidden * cfg.heads
        node_features = cfg.global_features + cfg.local_features + 7
        self.rounds = nn.ModuleList(
            _Round(node_features, width, cfg) for _ in range(cfg.iterations)
        )

    @property
    def n_vertices(self) -> int:
        """Number of template vertices N."""
        return int(self.rest.shape[0])

    def use_template(self, template: TemplateMesh) -> None:
        """Predict ``template``'s mesh from now on, with the same weights.

        The weights are the same for every template (the nodes' features, the attention over
        the template's edges and the decoders are per vertex); what changes are the template's
        buffers (rest positions, boundary, keypoints, sender table, the yaw search's
        footprints), computed once per template and device and then reused.
        """
        identity, buffers = self._buffers_of(template, self.rest.device)
        for name, tensor in buffers.items():
            setattr(self, name, tensor)
        self.template_identity = identity

    def _buffers_of(self, template: TemplateMesh, device: torch.device) -> tuple[dict, dict]:
        """The template's identity and buffers on ``device`` (cached)."""
        identity = template_identity(template)
        key = (identity["sha1"], tuple(template.keypoint_indices.tolist()), str(device))
        if key not in self._template_buffers:
            neighbours, padding = neighbour_table(template.n_vertices, template.edges)
            buffers = {
                "rest": torch.as_tensor(template.vertices, dtype=torch.float32),
                "boundary": torch.as_tensor(template.is_boundary, dtype=torch.float32),
                "keypoints": torch.as_tensor(template.keypoint_indices, dtype=torch.long),
                "neighbours": neighbours,
                "padding": padding,
                "upright_footprint": torch.as_tensor(self._footprint(template, 0.0)).float(),
                **self._yaw_search(template),
            }
            buffers = {name: tensor.to(device) for name, tensor in buffers.items()}
            self._template_buffers[key] = (identity, buffers)
        return self._template_buffers[key]

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """(B, 1, R, R) height images -> (B, N, 3) meshes in the image's local frame, metres."""
        return self.predict_with_frames(image)[0]

    def predict_with_frames(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, 3) predicted meshes and the (B,) canonical frames they were predicted in."""
        self._check_images(image)
        frames = self.canonical_yaw(image)
        return self.forward_rounds(image, frames)[-1], frames

    def _check_images(self, image: torch.Tensor) -> None:
        """Raise a ValueError unless ``image`` is a (B, 1, R, R) batch of this model's size."""
        size = self.config.image_size
        if image.ndim != 4 or image.shape[1:] != (1, size, size):
            raise ValueError(
                f"expected images of shape (B, 1, {size}, {size}), got {tuple(image.shape)}"
            )

    def canonical_yaw(self, image: torch.Tensor) -> torch.Tensor:
        """(B,) the orientation each image's panel lies at.

        The candidate frame (:meth:`candidate_yaws`) that the orientation scorer finds most
        upright; the first candidate (the search's best) where they score alike.
        """
        with torch.no_grad():
            candidates = self.candidate_yaws(image)
            logits = self.upright_logits(image, candidates)
            return candidates.gather(1, logits.argmax(dim=1, keepdim=True)).squeeze(1)

    def candidate_yaws(self, image: torch.Tensor) -> torch.Tensor:
        """(B, 2 K) candidate frames, each search peak as found and turned by 180°.

        The footprint search's ``K = frame_peaks`` best local maxima (over ±20°), then the same
        turned by 180°, in that order.
        """
        with torch.no_grad():
            if self.config.yaw_hypotheses == 0:
                peaks = image.new_zeros((image.shape[0], 1))
            else:
                score = self.yaw_scores(image)
                reach = max(1, round(self.config.yaw_hypotheses / 18))
                neighbours = torch.stack(
                    [score.roll(k, dims=1) for k in range(-reach, reach + 1) if k], dim=0
                )
                is_peak = score >= neighbours.amax(dim=0)
                count = min(self.config.frame_peaks, score.shape[1])
                values, index = score.where(is_peak, -torch.inf).topk(count, dim=1)
                index = torch.where(torch.isfinite(values), index, index[:, :1])
                peaks = self.yaws[index]
            return wrap_angle(torch.cat([peaks, peaks + torch.pi], dim=1))

    def upright_logits(self, image: torch.Tensor, yaws: torch.Tensor) -> torch.Tensor:
        """(B, C) the orientation scorer's logits of (B, 1, R, R) images turned by ``-yaws``.

        Args:
            image: the images.
            yaws: (B, C) turns to score per image.
        """
        batch, count = yaws.shape
        turned = rotate_images(image.repeat_interleave(count, dim=0), yaws.reshape(-1))
        return self.orientation(turned, self.upright_footprint).view(batch, count)

    def forward_rounds(
        self, image: torch.Tensor, yaw: torch.Tensor | None = None
    ) -> list[torch.Tensor]:
        """The (B, N, 3) meshes of the rigid stage and of every round; the last is the prediction.

        Args:
            image: (B, 1, R, R) height images.
            yaw: (B,) canonical frame to predict in (default: :meth:`canonical_yaw`; training
                passes one so that the rounds learn from the frames inference will give them).

        The rigid stage turns and shifts the template in the canonical frame by a pose regressed
        from the global feature (``(cos, sin)`` normalised, and an xy shift); the rounds add
        per-vertex corrections; every stage is turned back by ``yaw``.
        """
        self._check_images(image)
        if yaw is None:
            yaw = self.canonical_yaw(image)
        batch = image.shape[0]
        maps, pooled = self.encoder(rotate_images(image, yaw))
        global_feature = functional.elu(self.global_projection(pooled))
        constant = torch.cat(
            [
                global_feature.unsqueeze(1).expand(-1, self.n_vertices, -1),
                self.rest.expand(batch, -1, -1),
                self.boundary.view(1, -1, 1).expand(batch, -1, -1),
            ],
            dim=-1,
        )
        mesh = self._rigid(self.pose(global_feature))
        meshes = [mesh]
        for round_ in self.rounds:
            local = self.local_projection(self._sample(maps, mesh.detach()))
            nodes = torch.cat([constant, local, mesh], dim=-1)
            mesh = mesh + round_(nodes, self.neighbours, self.padding)
            meshes.append(mesh)
        return [turn_meshes(m, yaw) for m in meshes]

    def initial_yaw(self, image: torch.Tensor) -> torch.Tensor:
        """(B,) the hypothesis yaw whose turned template best matches each image's footprint.

        0 for every image when ``yaw_hypotheses`` is 0.
        """
        if self.config.yaw_hypotheses == 0:
            return image.new_zeros(image.shape[0])
        with torch.no_grad():
            return self.yaws[self.yaw_scores(image).argmax(dim=-1)]

    def yaw_scores(self, image: torch.Tensor) -> torch.Tensor:
        """(B, H) footprint score of every hypothesis yaw (no gradients).

        The fraction of template vertices that land on fabric pixels plus the fraction of
        fabric pixels inside the turned template's footprint.
        """
        with torch.no_grad():
            occupied = (image > 0.0).float()
            batch, hypotheses = image.shape[0], self.yaws.shape[0]
            on_fabric = functional.grid_sample(
                occupied,
                self.turned_vertices.view(1, 1, -1, 2).expand(batch, -1, -1, -1),
                align_corners=False,
            ).view(batch, hypotheses, -1)
            flat = occupied.view(batch, -1)
            inside = flat @ self.turned_footprints.view(hypotheses, -1).T
            return on_fabric.mean(-1) + inside / flat.sum(-1, keepdim=True).clamp(min=1.0)

    def _yaw_search(self, template: TemplateMesh) -> dict[str, torch.Tensor]:
        """The yaw search's buffers: hypothesis yaws, turned vertices and footprints."""
        cfg = self.config
        count = cfg.yaw_hypotheses
        yaws = np.arange(count) * (2.0 * np.pi / max(count, 1))
        c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
        x, y = template.vertices[:, 0], template.vertices[:, 1]
        turned = np.stack([c * x - s * y, s * x + c * y], axis=-1)
        grid = np.stack([turned[..., 0], -turned[..., 1]], axis=-1) * (2.0 / cfg.extent_m)
        footprints = np.zeros((count, cfg.image_size**2), dtype=np.float32)
        for k, yaw in enumerate(yaws):
            footprints[k] = self._footprint(template, yaw).reshape(-1)
        return {
            "yaws": torch.as_tensor(yaws, dtype=torch.float32),
            "turned_vertices": torch.as_tensor(grid, dtype=torch.float32),
            "turned_footprints": torch.as_tensor(footprints),
        }

    def _footprint(self, template: TemplateMesh, yaw: float) -> np.ndarray:
        """(R, R) mask of the template turned by ``yaw``, in the image geometry."""
        import cv2

        size, extent = self.config.image_size, self.config.extent_m
        c, s = np.cos(yaw), np.sin(yaw)
        x, y = template.vertices[:, 0], template.vertices[:, 1]
        pixel = size / extent
        columns = (c * x - s * y + extent / 2.0) * pixel - 0.5
        rows = (extent / 2.0 - (s * x + c * y)) * pixel - 0.5
        corners = np.round(np.stack([columns, rows], axis=-1) * 16).astype(np.int32)
        mask = np.zeros((size, size), dtype=np.uint8)
        cv2.fillPoly(mask, list(corners[template.faces]), 1, cv2.LINE_8, 4)
        return mask

    def _rigid(self, pose: torch.Tensor) -> torch.Tensor:
        """(B, 4) ``(cos, sin, x, y)`` -> (B, N, 3) template turned and shifted in the plane."""
        direction = pose[:, :2] / torch.linalg.vector_norm(pose[:, :2], dim=1, keepdim=True).clamp(
            min=1e-6
        )
        c, s = direction[:, 0:1], direction[:, 1:2]
        x, y = self.rest[:, 0], self.rest[:, 1]
        return torch.stack(
            [
                c * x - s * y + pose[:, 2:3],
                s * x + c * y + pose[:, 3:4],
                self.rest[:, 2].expand_as(c * x),
            ],
            dim=-1,
        )

    def _sample(self, maps: list[torch.Tensor], mesh: torch.Tensor) -> torch.Tensor:
        """(B, N, C) bilinear features of the maps at the mesh's xy (x right, y up the image)."""
        scale = 2.0 / self.config.extent_m
        grid = torch.stack([mesh[..., 0], -mesh[..., 1]], dim=-1).unsqueeze(1) * scale
        features = [
            functional.grid_sample(m, grid, align_corners=False, padding_mode="border")
            for m in maps
        ]
        return torch.cat(features, dim=1).squeeze(2).transpose(1, 2)

    def predict(self, image: np.ndarray) -> np.ndarray:
        """(R, R) height image -> (N, 3) mesh in the local frame (no gradients, eval mode)."""
        was_training = self.training
        self.eval()
        device = self.rest.device
        with torch.inference_mode():
            batch = torch.as_tensor(np.asarray(image, dtype=np.float32), device=device)[None, None]
            mesh = self(batch)[0].double().cpu().numpy()
        self.train(was_training)
        return mesh


class _Round(nn.Module):
    """One prediction round: embed node features, GATv2 layers with residuals, decode xyz."""

    def __init__(self, in_features: int, width: int, cfg: MeshGATConfig) -> None:
        super().__init__()
        self.embed = nn.Linear(in_features, width)
        self.layers = nn.ModuleList(
            GATv2Layer(width, cfg.hidden, cfg.heads, cfg.negative_slope) for _ in range(cfg.layers)
        )
        self.norms = nn.ModuleList(nn.LayerNorm(width) for _ in range(cfg.layers))
        self.decode = nn.Sequential(nn.Linear(width, width), nn.ELU(), nn.Linear(width, 3))
        nn.init.zeros_(self.decode[-1].weight)
        nn.init.zeros_(self.decode[-1].bias)

    def forward(self, nodes: torch.Tensor, neighbours: torch.Tensor, padding: torch.Tensor):
        x = functional.elu(self.embed(nodes))
        for layer, norm in zip(self.layers, self.norms, strict=True):
            x = norm(x + functional.elu(layer(x, neighbours, padding)))
        return self.decode(x)
