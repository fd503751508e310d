"""Twin delayed DDPG (Fujimoto et al., 2018), CleanRL style.

Hyperparameters are the paper's Table 4 (data collection for HalfCheetah-Vel): Adam with critic
lr 1e-3 and actor lr 1e-4, batch 256, 256 units per hidden layer, discount 0.99, target rate
0.01, policy delay 2, target policy noise 0.2 clipped at 0.5, exploration noise 0.1. Noise
scales are in units of the action half-range (CleanRL's convention; all these envs have
bounds [-1, 1], where it makes no difference). Two hidden layers by default, `hidden=(256,)`
gives the table's one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from cugro_ros.core.agents.networks import QNetwork, action_scaling, adam, mlp, seeded_init, soft_update
from cugro_ros.core.agents.replay import Batch


@dataclass
class TD3Config:
    critic_lr: float = 1e-3          # Table 4: value learning rate
    actor_lr: float = 1e-4           # Table 4: policy learning rate
    batch_size: int = 256            # Table 4
    hidden: tuple[int, ...] = (256, 256)
    gamma: float = 0.99              # Table 4: discount factor
    tau: float = 0.01                # Table 4: target network update rate
    policy_delay: int = 2            # Table 4: frequency of delayed policy updates
    policy_noise: float = 0.2        # Table 4: target policy smoothing noise
    noise_clip: float = 0.5          # Table 4: range to clip target policy noise
    exploration_noise: float = 0.1   # Table 4

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)


class Actor(nn.Module):
    """Deterministic policy mu(s) = tanh(f(s)) * scale + bias."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], low, high):
        super().__init__()
        self.net = mlp(obs_dim, act_dim, hidden)
        scale, bias = action_scaling(low, high)
        self.register_buffer("action_scale", scale)
        self.register_buffer("action_bias", bias)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs)) * self.action_scale + self.action_bias


class TD3:
    kind = "td3"

    def __init__(self, obs_dim: int, act_dim: int, action_low, action_high, config: TD3Config | None = None,
                 seed: int = 0):
        self.config = cfg = config or TD3Config()
        self.action_low = np.asarray(action_low, dtype=np.float64)
        self.action_high = np.asarray(action_high, dtype=np.float64)
        self.low_t = torch.as_tensor(action_low, dtype=torch.float32)
        self.high_t = torch.as_tensor(action_high, dtype=torch.float32)
        with seeded_init(seed):
            self.actor = Actor(obs_dim, act_dim, cfg.hidden, action_low, action_high)
            self.qf1 = QNetwork(obs_dim, act_dim, cfg.hidden)
            self.qf2 = QNetwork(obs_dim, act_dim, cfg.hidden)
            self.actor_target = Actor(obs_dim, act_dim, cfg.hidden, action_low, action_high)
            self.qf1_target = QNetwork(obs_dim, act_dim, cfg.hidden)
            self.qf2_target = QNetwork(obs_dim, act_dim, cfg.hidden)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.qf1_target.load_state_dict(self.qf1.state_dict())
        self.qf2_target.load_state_dict(self.qf2.state_dict())
        self.generator = torch.Generator().manual_seed(seed)
        self.q_optimizer = adam([*self.qf1.parameters(), *self.qf2.parameters()], cfg.critic_lr)
        self.actor_optimizer = adam(self.actor.parameters(), cfg.actor_lr)
        self.updates = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """mu(s), plus N(0, (0.1 scale)^2) exploration noise unless `deterministic`; clipped to bounds."""
        o = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
        a = self.actor(o)[0]
        if not deterministic:
            scale = self.actor.action_scale
            a = a + torch.randn(a.shape, generator=self.generator) * scale * self.config.exploration_noise
        return np.clip(a.double().numpy(), self.action_low, self.action_high)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg = self.config
        scale = self.actor.action_scale
        # Critic: y = r + gamma (1 - terminated) min_i Q'_i(s', clip(mu'(s') + clip(eps, -c, c)))
        with torch.no_grad():
            noise = (torch.randn(batch.actions.shape, generator=self.generator) * cfg.policy_noise)
            noise = noise.clamp(-cfg.noise_clip, cfg.noise_clip) * scale
            next_actions = torch.max(torch.min(self.actor_target(batch.next_obs) + noise, self.high_t), self.low_t)
            q_next = torch.min(self.qf1_target(batch.next_obs, next_actions),
                               self.qf2_target(batch.next_obs, next_actions))
            target = batch.rewards + (1.0 - batch.terminated) * cfg.gamma * q_next
        q1, q2 = self.qf1(batch.obs, batch.actions), self.qf2(batch.obs, batch.actions)
        qf_loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.q_optimizer.zero_grad()
        qf_loss.backward()
        self.q_optimizer.step()
        info = {"qf_loss": qf_loss.item(), "q1": q1.mean().item()}

        if self.updates % cfg.policy_delay == 0:
            # Delayed actor: maximise Q_1(s, mu(s)); then move all targets by tau
            actor_loss = -self.qf1(batch.obs, self.actor(batch.obs)).mean()
            self.actor_optimizer.zero_grad()
            actor_loss.backward()
            self.actor_optimizer.step()
            info["actor_loss"] = actor_loss.item()
            soft_update(self.actor_target, self.actor, cfg.tau)
            soft_update(self.qf1_target, self.qf1, cfg.tau)
            soft_update(self.qf2_target, self.qf2, cfg.tau)
        self.updates += 1
        return info

    def state_dict(self) -> dict[str, torch.Tensor]:
        out = {}
        for name in ("actor", "actor_target", "qf1", "qf2", "qf1_target", "qf2_target"):
            for key, value in getattr(self, name).state_dict().items():
                out[f"{name}.{key}"] = value.detach().clone()
        return out
