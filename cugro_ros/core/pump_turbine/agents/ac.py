"""One-step / N-step actor-critic (seed 002, Sec. 2.2.2, Eqs. 28-33).

The agent acts N steps (or to the end of the episode), then, with the N-step return G_t
bootstrapped from V at the rollout's end and the advantage D_t = G_t - V(S_t; phi) (Eq. 29):

    actor   theta <- theta + alpha_actor  sum_t grad ln pi(A_t | S_t; theta) D_t   (Eqs. 30, 32)
    critic  phi   <- phi   - alpha_critic sum_t grad (G_t - V(S_t; phi))^2          (Eqs. 31, 33)

plus the entropy bonus w H[pi(. | S_t)] in the actor's objective (the thesis's entropy loss weight).
`horizon = 1` is the one-step actor-critic. Defaults: Table 18 (NN3.5, 32 neurons; both learning
rates 1e-3; entropy weight 10 %), Table 7 (gamma 0.99, L2 0.005); N = 32 is MATLAB's default look-ahead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from cugro_ros.core.pump_turbine.agents.on_policy import (
    OnPolicyAgent,
    OnPolicyConfig,
    Rollout,
    gaussian_entropy,
    gaussian_log_prob,
)


@dataclass(frozen=True)
class ACConfig(OnPolicyConfig):
    agent: ClassVar[str] = "ac"
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    horizon: int = 32                 # N: steps per update
    update_at_episode_end: bool = True
    gae_lambda: float = 1.0           # 1: the plain N-step return of Eq. 29
    batch_size: int = 1               # unused: the loop's minibatch size

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.actor_lr <= 0:
            raise ValueError(f"ac: actor_lr must be > 0, got {self.actor_lr}")


class AC(OnPolicyAgent):
    kind = "ac"
    config_class = ACConfig

    def update_from(self, r: Rollout) -> dict[str, float]:
        adv, returns = self.advantages(r)                                   # D_t, G_t
        mean, std = self.actor(r.obs)
        log_pi = gaussian_log_prob(r.u, mean, std)
        entropy = gaussian_entropy(std)
        actor_loss = -(log_pi * adv).sum() - self.config.entropy_weight * entropy.sum()   # Eq. 30 (ascent)
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optimizer.step()
        critic_loss = ((returns - self.critic(r.obs).squeeze(1)) ** 2).sum()              # Eq. 31
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()
        return {"actor_loss": actor_loss.item(), "critic_loss": critic_loss.item(), "entropy": entropy.mean().item()}
