"""Soft actor-critic (Haarnoja et al., 2018) with automatic entropy tuning, CleanRL style.

Hyperparameters are the paper's Table 3 (data collection for Swimmer, Hopper and Walker):
Adam with lr 1e-4 for the critic, the actor and alpha, initial alpha 0.2, batch 256, 256 units
per hidden layer, discount 0.99, target rate 0.01. The table says one hidden layer; the default
here is two (the brief's 2x256, CleanRL's and the SAC paper's choice); `hidden=(256,)` gives the
table's network.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from cugro_ros.core.agents.networks import QNetwork, action_scaling, adam, mlp, seeded_init, soft_update
from cugro_ros.core.agents.replay import Batch

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclass
class SACConfig:
    critic_lr: float = 1e-4      # Table 3: value learning rate
    actor_lr: float = 1e-4       # Table 3: policy learning rate
    alpha_lr: float = 1e-4       # Table 3: alpha learning rate
    alpha: float = 0.2           # Table 3: (initial) temperature
    autotune: bool = True        # tune alpha towards target entropy -|A|
    batch_size: int = 256        # Table 3
    hidden: tuple[int, ...] = (256, 256)
    gamma: float = 0.99          # Table 3: discount factor
    tau: float = 0.01            # Table 3: target network update rate
    policy_frequency: int = 1    # actor (and alpha) update every n critic updates

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy, rescaled to the env's action bounds."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], low, high):
        super().__init__()
        self.net = mlp(obs_dim, 2 * act_dim, hidden)
        scale, bias = action_scaling(low, high)
        self.register_buffer("action_scale", scale)
        self.register_buffer("action_bias", bias)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        # squash log_std smoothly into [LOG_STD_MIN, LOG_STD_MAX]
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1.0)
        return mean, log_std

    def sample(self, obs: torch.Tensor, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised a = tanh(mu + sigma * eps) * scale + bias and its log-probability."""
        mean, log_std = self(obs)
        std = log_std.exp()
        eps = torch.randn(mean.shape, generator=generator)
        x = mean + std * eps
        y = torch.tanh(x)
        action = y * self.action_scale + self.action_bias
        # log pi(a|s) = log N(x; mu, sigma) - sum log(scale * (1 - tanh(x)^2))   (change of variables)
        log_prob = -0.5 * eps.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)
        log_prob = log_prob - torch.log(self.action_scale * (1.0 - y.pow(2)) + 1e-6)
        return action, log_prob.sum(dim=1, keepdim=True)

    def mean_action(self, obs: torch.Tensor) -> torch.Tensor:
        mean, _ = self(obs)
        return torch.tanh(mean) * self.action_scale + self.action_bias


class SAC:
    kind = "sac"

    def __init__(self, obs_dim: int, act_dim: int, action_low, action_high, config: SACConfig | None = None,
                 seed: int = 0):
        self.config = cfg = config or SACConfig()
        self.action_low = np.asarray(action_low, dtype=np.float64)
        self.action_high = np.asarray(action_high, dtype=np.float64)
        with seeded_init(seed):
            self.actor = Actor(obs_dim, act_dim, cfg.hidden, action_low, action_high)
            self.qf1 = QNetwork(obs_dim, act_dim, cfg.hidden)
            self.qf2 = QNetwork(obs_dim, act_dim, cfg.hidden)
            self.qf1_target = QNetwork(obs_dim, act_dim, cfg.hidden)
            self.qf2_target = QNetwork(obs_dim, act_dim, cfg.hidden)
        self.qf1_target.load_state_dict(self.qf1.state_dict())
        self.qf2_target.load_state_dict(self.qf2.state_dict())
        self.generator = torch.Generator().manual_seed(seed)
        self.q_optimizer = adam([*self.qf1.parameters(), *self.qf2.parameters()], cfg.critic_lr)
        self.actor_optimizer = adam(self.actor.parameters(), cfg.actor_lr)
        self.log_alpha = torch.tensor(math.log(cfg.alpha), requires_grad=cfg.autotune)
        self.target_entropy = -float(act_dim)  # heuristic target: -|A|
        self.alpha_optimizer = adam([self.log_alpha], cfg.alpha_lr) if cfg.autotune else None
        self.updates = 0

    @property
    def alpha(self) -> float:
        return self.log_alpha.exp().item()

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """A stochastic action for exploration, or tanh(mean) when `deterministic` (evaluation)."""
        o = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
        a = self.actor.mean_action(o) if deterministic else self.actor.sample(o, self.generator)[0]
        return np.clip(a[0].double().numpy(), self.action_low, self.action_high)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg = self.config
        alpha = self.log_alpha.exp().detach()
        # Critic: y = r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s')),  a' ~ pi(.|s')
        with torch.no_grad():
            next_actions, next_log_pi = self.actor.sample(batch.next_obs, self.generator)
            q_next = torch.min(self.qf1_target(batch.next_obs, next_actions),
                               self.qf2_target(batch.next_obs, next_actions)) - alpha * next_log_pi
            target = batch.rewards + (1.0 - batch.terminated) * cfg.gamma * q_next
        q1, q2 = self.qf1(batch.obs, batch.actions), self.qf2(batch.obs, batch.actions)
        qf_loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.q_optimizer.zero_grad()
        qf_loss.backward()
        self.q_optimizer.step()
        info = {"qf_loss": qf_loss.item(), "q1": q1.mean().item()}

        if self.updates % cfg.policy_frequency == 0:
            # Actor: minimise E[alpha log pi(a|s) - min_i Q_i(s, a)],  a ~ pi(.|s) reparameterised
            actions, log_pi = self.actor.sample(batch.obs, self.generator)
            q_pi = torch.min(self.qf1(batch.obs, actions), self.qf2(batch.obs, actions))
            actor_loss = (alpha * log_pi - q_pi).mean()
            self.actor_optimizer.zero_grad()
            actor_loss.backward()
            self.actor_optimizer.step()
            info["actor_loss"] = actor_loss.item()
            if self.alpha_optimizer is not None:
                # Temperature: minimise E[-alpha (log pi(a|s) + target_entropy)]
                alpha_loss = (-self.log_alpha.exp() * (log_pi.detach() + self.target_entropy)).mean()
                self.alpha_optimizer.zero_grad()
                alpha_loss.backward()
                self.alpha_optimizer.step()
                info["alpha_loss"] = alpha_loss.item()
        info["alpha"] = self.alpha

        soft_update(self.qf1_target, self.qf1, cfg.tau)
        soft_update(self.qf2_target, self.qf2, cfg.tau)
        self.updates += 1
        return info

    def state_dict(self) -> dict[str, torch.Tensor]:
        """All weights (and log alpha) as one flat name -> tensor map (safetensors-friendly)."""
        out = {"log_alpha": self.log_alpha.detach().clone()}
        for name in ("actor", "qf1", "qf2", "qf1_target", "qf2_target"):
            for key, value in getattr(self, name).state_dict().items():
                out[f"{name}.{key}"] = value.detach().clone()
        return out
