"""Implicit quantile networks (Dabney et al. 2018) as GAC's reproduction report (seed 001) uses them: the
cosine embedding of a quantile vector, the one-pass actor G(s, tau) and the Huber quantile loss (report
Eqs. 4-5). Shared: GAC (core/gac) trains its actor with them, CuGRO's one-pass behaviour model
(core/cugro/one_pass.py) is one."""

from __future__ import annotations

import math

import torch
from torch import nn

from cugro_ros.core.agents.networks import mlp


def cosine_embedding(tau: torch.Tensor, features: int) -> torch.Tensor:
    """cos(pi i tau) for i = 0 .. features-1, over the last dimension: (..., d) -> (..., d * features)."""
    i = torch.arange(features, dtype=tau.dtype, device=tau.device)
    return torch.cos(math.pi * tau[..., None] * i).flatten(-2)


class IQNActor(nn.Module):
    """G(s, tau) in [-1, 1]^A: psi(s) * phi(tau) (Hadamard product, as IQN combines them) -> MLP -> tanh."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], features: int):
        super().__init__()
        self.act_dim, self.features = act_dim, features
        width = hidden[0]
        self.state = nn.Sequential(nn.Linear(obs_dim, width), nn.ReLU())
        self.quantile = nn.Sequential(nn.Linear(act_dim * features, width), nn.ReLU())
        self.head = mlp(width, act_dim, hidden[1:])

    def forward(self, obs: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """obs (B, obs_dim), tau (B, A) -> (B, A)."""
        return torch.tanh(self.head(self.state(obs) * self.quantile(cosine_embedding(tau, self.features))))


def huber_quantile_loss(target: torch.Tensor, prediction: torch.Tensor, tau: torch.Tensor,
                        kappa: float) -> torch.Tensor:
    """Report Eqs. 4-5, elementwise: |tau - 1{u < 0}| L_kappa(u) / kappa with u = target - prediction."""
    u = target - prediction
    huber = torch.where(u.abs() <= kappa, 0.5 * u ** 2, kappa * (u.abs() - 0.5 * kappa))
    return (tau - (u.detach() < 0).float()).abs() * huber / kappa
