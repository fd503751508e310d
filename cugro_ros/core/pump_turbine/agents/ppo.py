"""Proximal Policy Optimization (Schulman et al. 2017) as the thesis runs it (seed 002, Sec. 2.2.2,
Eq. 37, Algorithm 2).

After `horizon` steps: advantages D_t (GAE, MATLAB's default), then `epochs` passes over shuffled
minibatches of M, each maximising the clipped surrogate plus the entropy bonus,

    J(theta) = E[ min(r_t(theta) D_t, clip(r_t(theta), 1 - c, 1 + c) D_t) ] + w E[H(pi(. | S_t))],
    r_t(theta) = pi(A_t | S_t; theta) / pi(A_t | S_t; theta_old)                            (Eq. 34)

(`clipped_surrogate` writes Eq. 37's three cases out), and fitting the critic to D_t + V_old(S_t).
Defaults: Tables 7 and 10 (NN3.5, 32 neurons; actor 1e-3, critic 1e-4; entropy weight 10 %;
minibatch 128; gamma 0.99; L2 0.005); clip factor 0.2, horizon 512, 3 epochs, GAE factor 0.95 are
MATLAB's defaults, which the thesis ran without restating them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from cugro_ros.core.pump_turbine.agents.on_policy import (
    OnPolicyAgent,
    OnPolicyConfig,
    Rollout,
    gaussian_entropy,
    gaussian_log_prob,
)


@dataclass(frozen=True)
class PPOConfig(OnPolicyConfig):
    agent: ClassVar[str] = "ppo"
    actor_lr: float = 1e-3
    epochs: int = 3
    clip: float = 0.2
    normalize_advantages: bool = False   # MATLAB's default: none

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (self.actor_lr > 0 and self.epochs >= 1 and 0 < self.clip < 1):
            raise ValueError(f"ppo: actor_lr > 0, epochs >= 1, clip in (0, 1) needed, got {self}")


def clipped_surrogate(ratio: torch.Tensor, adv: torch.Tensor, clip: float) -> torch.Tensor:
    """Eq. 37 per time step: (1 - c) D if r <= 1 - c and D < 0; (1 + c) D if r >= 1 + c and D > 0; r D otherwise."""
    low = (ratio <= 1.0 - clip) & (adv < 0)
    high = (ratio >= 1.0 + clip) & (adv > 0)
    return torch.where(low, (1.0 - clip) * adv, torch.where(high, (1.0 + clip) * adv, ratio * adv))


class PPO(OnPolicyAgent):
    kind = "ppo"
    config_class = PPOConfig

    def update_from(self, r: Rollout) -> dict[str, float]:
        cfg = self.config
        adv, returns = self.advantages(r)
        if cfg.normalize_advantages and adv.numel() > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        with torch.no_grad():
            log_pi_old = gaussian_log_prob(r.u, *self.actor(r.obs))
        n = r.obs.shape[0]
        info: dict[str, float] = {}
        for _ in range(cfg.epochs):
            order = torch.randperm(n, generator=self.generator)
            for start in range(0, n, cfg.batch_size):
                idx = order[start:start + cfg.batch_size]
                mean, std = self.actor(r.obs[idx])
                ratio = torch.exp(gaussian_log_prob(r.u[idx], mean, std) - log_pi_old[idx])      # Eq. 34
                entropy = gaussian_entropy(std).mean()
                actor_loss = -clipped_surrogate(ratio, adv[idx], cfg.clip).mean() - cfg.entropy_weight * entropy
                self.actor_optimizer.zero_grad(set_to_none=True)
                actor_loss.backward()
                self.actor_optimizer.step()
                critic_loss = self.critic_step(r.obs[idx], returns[idx])
                info = {"actor_loss": actor_loss.item(), "critic_loss": critic_loss, "entropy": entropy.item(),
                        "clipped": float(((ratio - 1.0).abs() > cfg.clip).float().mean())}
        return info
