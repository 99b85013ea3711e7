"""MACT as a LeRobot policy: training loss, action chunks and temporal ensembling.

LeRobot's factory finds :class:`MACTPolicy` here by the name of its config's module
(``configuration_mact`` -> ``modeling_mact``); the network is in
:mod:`control.policies.mact.network_mact`.
"""

from __future__ import annotations

from collections import deque

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor

from control.policies.mact.configuration_mact import MACTConfig, MACTPaperConfig
from control.policies.mact.features import ACTION
from control.policies.mact.network_mact import ACTION_IS_PAD, MACTNetwork


class TemporalEnsembler:
    """Temporal ensembling of overlapping action chunks (ACT's Algorithm 2), one chunk a tick.

    Every tick a new ``(B, N_h, A)`` chunk predicts the next ``N_h`` steps. The action for a
    step is the weighted mean of every prediction made for it; the ``i``-th prediction for a
    step (``i = 0`` the oldest) weighs ``exp(-coeff * i)``, so a positive ``coeff`` favours the
    older, more settled predictions.

    Args:
        coeff: the exponential weighting coefficient ``m``.
        chunk_size: ``N_h``.
    """

    def __init__(self, coeff: float, chunk_size: int) -> None:
        self.coeff = coeff
        self.chunk_size = chunk_size
        self.reset()

    def reset(self) -> None:
        """Forget every prediction (a new episode)."""
        self.sums: Tensor | None = None
        self.weights: Tensor | None = None
        self.counts: Tensor | None = None

    def update(self, chunk: Tensor) -> Tensor:
        """Add this tick's chunk and return the ``(B, A)`` action for the current step."""
        if self.sums is None:
            self.sums = torch.zeros_like(chunk)
            self.weights = chunk.new_zeros(self.chunk_size)
            self.counts = chunk.new_zeros(self.chunk_size)
        weight = torch.exp(-self.coeff * self.counts)
        self.sums += chunk * weight[None, :, None]
        self.weights += weight
        self.counts += 1
        action = self.sums[:, 0] / self.weights[0]
        self.sums = torch.cat([self.sums[:, 1:], torch.zeros_like(self.sums[:, :1])], dim=1)
        self.weights = torch.cat([self.weights[1:], self.weights.new_zeros(1)])
        self.counts = torch.cat([self.counts[1:], self.counts.new_zeros(1)])
        return action


class MACTPolicy(PreTrainedPolicy):
    """The Mesh Action Chunking Transformer (``--policy.type=mact``).

    Trained with the L1 error of the predicted action chunk (padding masked out, averaged over
    the chunk) plus ``kl_weight`` times the KL divergence of the CVAE's ``z`` from N(0, I). At
    deployment ``z`` = 0 and :meth:`select_action` runs one forward per call: with
    ``temporal_ensemble_coeff`` set it ensembles the overlapping chunks, else it executes
    ``n_action_steps`` of each chunk.

    Args:
        config: the policy's configuration, its features set (LeRobot's factory sets them from
            the dataset).
        **kwargs: what LeRobot's factory passes besides (``dataset_stats``, ``dataset_meta``);
            MACT needs none of it.
    """

    config_class = MACTConfig
    name = "mact"

    def __init__(self, config: MACTConfig, **kwargs: object) -> None:
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.model = MACTNetwork(config)
        self.reset()

    def get_optim_params(self) -> list[dict[str, object]]:
        """One AdamW parameter group."""
        return [{"params": [p for p in self.parameters() if p.requires_grad]}]

    def reset(self) -> None:
        """Clear the ensemble or the action queue (call at the start of each episode)."""
        if self.config.temporal_ensemble_coeff is None:
            self._queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        else:
            self._ensembler = TemporalEnsembler(
                self.config.temporal_ensemble_coeff, self.config.chunk_size
            )

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: object) -> Tensor:
        """The ``(B, N_h, 8)`` normalised action chunk of a preprocessed observation (z = 0)."""
        self.eval()
        return self.model(batch)[0]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: object) -> Tensor:
        """The ``(B, 8)`` normalised action for this tick of a preprocessed observation."""
        if self.config.temporal_ensemble_coeff is not None:
            return self._ensembler.update(self.predict_action_chunk(batch))
        if not self._queue:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._queue.extend(chunk.transpose(0, 1))
        return self._queue.popleft()

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """The loss of a preprocessed batch and its ``l1_loss`` (and ``kld_loss`` in training).

        Outside training mode ``z`` = 0 and the loss is the L1 term alone.
        """
        actions, mu, log_variance = self.model(batch)
        valid = ~batch[ACTION_IS_PAD]
        l1 = F.l1_loss(actions, batch[ACTION], reduction="none").mean(-1)
        l1 = (l1 * valid).sum() / valid.sum().clamp(min=1)
        if mu is None:
            return l1, {"l1_loss": l1.item()}
        kld = (-0.5 * (1 + log_variance - mu.pow(2) - log_variance.exp())).sum(-1).mean()
        loss = l1 + self.config.kl_weight * kld
        return loss, {"l1_loss": l1.item(), "kld_loss": kld.item()}


class MACTPaperPolicy(MACTPolicy):
    """MACT in the method's layout (``--policy.type=mact_paper``, :class:`MACTPaperConfig`)."""

    config_class = MACTPaperConfig
    name = "mact_paper"
