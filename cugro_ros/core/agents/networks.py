"""Small building blocks the agents share: an MLP, Polyak averaging, seeded construction."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import torch
from torch import nn


def mlp(in_dim: int, out_dim: int, hidden: Sequence[int], activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    """Linear -> activation for each hidden width, then a final Linear(out_dim)."""
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        layers += [nn.Linear(last, width), activation()]
        last = width
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


class QNetwork(nn.Module):
    """Q(s, a): an MLP on the concatenated observation and action (SAC's and TD3's critics)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int]):
        super().__init__()
        self.net = mlp(obs_dim + act_dim, 1, hidden)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=1))


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """theta_target <- tau * theta + (1 - tau) * theta_target   (Polyak averaging), one fused call."""
    targets, sources = list(target.parameters()), list(source.parameters())
    if len(targets) != len(sources):
        raise ValueError(f"soft_update: {len(targets)} target parameters, {len(sources)} source parameters")
    torch._foreach_lerp_(targets, sources, tau)  # t + tau (s - t)


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the multi-tensor (foreach) kernels: the same update, less per-tensor overhead on CPU."""
    return torch.optim.Adam(params, lr=lr, foreach=True)


@contextmanager
def seeded_init(seed: int) -> Iterator[None]:
    """Build networks from `seed` without touching the caller's global torch RNG."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def action_scaling(low, high) -> tuple[torch.Tensor, torch.Tensor]:
    """(scale, bias) so that action = scale * u + bias maps u in [-1, 1] onto [low, high]."""
    low_t = torch.as_tensor(low, dtype=torch.float32)
    high_t = torch.as_tensor(high, dtype=torch.float32)
    return (high_t - low_t) / 2.0, (high_t + low_t) / 2.0
