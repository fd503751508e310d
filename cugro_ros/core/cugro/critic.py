"""Multi-head critic Q_theta^k(s, a): a shared trunk and one linear head per task.

The trunk is `num_layers` x (Linear + SiLU) on the concatenated (normalised) state and action;
head k is Linear(hidden, 1) and predicts task k's normalised Monte-Carlo return. Heads are added
as tasks arrive, up to `max_heads`.
"""

from __future__ import annotations

import torch
from torch import nn


class MultiHeadCritic(nn.Module):
    def __init__(self, state_dim: int, action_dim: int, hidden_dim: int = 512, num_layers: int = 3,
                 max_heads: int = 8):
        super().__init__()
        self.state_dim, self.action_dim = state_dim, action_dim
        self.hidden_dim, self.num_layers, self.max_heads = hidden_dim, num_layers, max_heads
        layers: list[nn.Module] = []
        width = state_dim + action_dim
        for _ in range(num_layers):
            layers += [nn.Linear(width, hidden_dim), nn.SiLU()]
            width = hidden_dim
        self.trunk = nn.Sequential(*layers)
        self.heads = nn.ModuleList()

    @property
    def num_heads(self) -> int:
        return len(self.heads)

    def add_head(self) -> int:
        """Append a freshly initialised head (torch's global RNG, seeded by the caller); its index."""
        if self.num_heads >= self.max_heads:
            raise ValueError(f"critic already has max_heads={self.max_heads} heads; raise config max_tasks")
        self.heads.append(nn.Linear(self.hidden_dim, 1))
        return self.num_heads - 1

    def ensure_heads(self, n: int) -> None:
        while self.num_heads < n:
            self.add_head()

    def features(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.trunk(torch.cat([states, actions], dim=-1))

    def all_heads(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(B, num_heads): every head on every pair (one trunk pass)."""
        h = self.features(states, actions)
        return torch.cat([head(h) for head in self.heads], dim=-1)

    def forward(self, states: torch.Tensor, actions: torch.Tensor, head: int | torch.Tensor) -> torch.Tensor:
        """(B,) Q^k(s, a); `head` is one index or a (B,) tensor of per-row indices."""
        if isinstance(head, int):
            if not 0 <= head < self.num_heads:
                raise IndexError(f"critic has {self.num_heads} heads, asked for head {head}")
            return self.heads[head](self.features(states, actions)).squeeze(-1)
        q = self.all_heads(states, actions)
        return q.gather(1, head.long().view(-1, 1)).squeeze(-1)

    def config(self) -> dict:
        return {"state_dim": self.state_dim, "action_dim": self.action_dim, "hidden_dim": self.hidden_dim,
                "num_layers": self.num_layers, "max_heads": self.max_heads}
