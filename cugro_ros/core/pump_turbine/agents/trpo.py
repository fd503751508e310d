"""Trust Region Policy Optimization (Schulman et al. 2015) (seed 002, Sec. 2.2.2, Eqs. 34-36).

After `horizon` steps: advantages D_t (GAE), then one natural-gradient step that maximises the
surrogate J(theta) = E[r_t(theta) D_t] + w E[H] (Eq. 35) subject to
E[KL(pi_old(. | S_t) || pi_theta(. | S_t))] <= delta (Eq. 36):

    g = grad J,  x = F^-1 g by `cg_iterations` of conjugate gradient (F: the Hessian of the mean KL,
    applied by double back-propagation, plus `damping` I),  step = sqrt(2 delta / x^T F x) x,

backtracked (halved up to `line_search_steps` times) until the KL constraint holds and J improved.
The critic is fitted like PPO's (`epochs` over minibatches). Defaults: Table 18 (NN3.5; critic 1e-4;
entropy weight 10 %), Table 7; KL limit 0.01, 10 CG and 10 line-search iterations are MATLAB's
defaults; the damping 0.1 is ours (with 1e-4 the tiny networks' F is near-singular).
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
class TRPOConfig(OnPolicyConfig):
    agent: ClassVar[str] = "trpo"
    kl_limit: float = 0.01            # delta, Eq. 36
    cg_iterations: int = 10
    damping: float = 0.1
    line_search_steps: int = 10
    epochs: int = 3                   # critic passes

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (self.kl_limit > 0 and self.cg_iterations >= 1 and self.damping >= 0 and self.line_search_steps >= 1
                and self.epochs >= 1):
            raise ValueError(f"trpo: kl_limit > 0, cg_iterations, line_search_steps, epochs >= 1, damping >= 0 "
                             f"needed, got {self}")


def gaussian_kl(mean0: torch.Tensor, std0: torch.Tensor, mean1: torch.Tensor, std1: torch.Tensor) -> torch.Tensor:
    """KL(N0 || N1) summed over action dimensions, (B,)."""
    return (torch.log(std1 / std0) + (std0 ** 2 + (mean0 - mean1) ** 2) / (2.0 * std1 ** 2) - 0.5).sum(dim=1)


def conjugate_gradient(fvp, g: torch.Tensor, iterations: int) -> torch.Tensor:
    """x ~ F^-1 g for a symmetric positive definite F given as a product fvp(v) = F v."""
    x = torch.zeros_like(g)
    r, p = g.clone(), g.clone()
    rr = r @ r
    for _ in range(iterations):
        fp = fvp(p)
        alpha = rr / (p @ fp + 1e-12)
        x += alpha * p
        r -= alpha * fp
        rr_new = r @ r
        if rr_new < 1e-12:
            break
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


class TRPO(OnPolicyAgent):
    kind = "trpo"
    config_class = TRPOConfig

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.params = list(self.actor.parameters())

    def _flat(self) -> torch.Tensor:
        return torch.cat([p.data.reshape(-1) for p in self.params])

    def _set_flat(self, flat: torch.Tensor) -> None:
        i = 0
        for p in self.params:
            p.data.copy_(flat[i:i + p.numel()].reshape(p.shape))
            i += p.numel()

    def update_from(self, r: Rollout) -> dict[str, float]:
        cfg = self.config
        adv, returns = self.advantages(r)
        with torch.no_grad():
            mean_old, std_old = self.actor(r.obs)
            log_pi_old = gaussian_log_prob(r.u, mean_old, std_old)

        def surrogate() -> torch.Tensor:                                              # Eq. 35 (+ entropy)
            mean, std = self.actor(r.obs)
            ratio = torch.exp(gaussian_log_prob(r.u, mean, std) - log_pi_old)
            return (ratio * adv).mean() + cfg.entropy_weight * gaussian_entropy(std).mean()

        def mean_kl() -> torch.Tensor:                                                # Eq. 36's left side
            mean, std = self.actor(r.obs)
            return gaussian_kl(mean_old, std_old, mean, std).mean()

        objective = surrogate()
        g = torch.cat([x.reshape(-1) for x in torch.autograd.grad(objective, self.params)])
        kl_grad = torch.cat([x.reshape(-1) for x in torch.autograd.grad(mean_kl(), self.params, create_graph=True)])

        def fvp(v: torch.Tensor) -> torch.Tensor:
            hv = torch.autograd.grad(kl_grad @ v, self.params, retain_graph=True)
            return torch.cat([x.reshape(-1) for x in hv]) + cfg.damping * v

        x = conjugate_gradient(fvp, g, cfg.cg_iterations)
        step = torch.sqrt(2.0 * cfg.kl_limit / (x @ fvp(x) + 1e-12)) * x
        old = self._flat()
        accepted, kl = 0.0, 0.0
        with torch.no_grad():
            base = float(objective)
            for k in range(cfg.line_search_steps):
                self._set_flat(old + (0.5 ** k) * step)
                kl = float(mean_kl())
                if kl <= cfg.kl_limit and float(surrogate()) > base:
                    accepted = 0.5 ** k
                    break
            else:
                self._set_flat(old)
                kl = 0.0
        n = r.obs.shape[0]
        critic_loss = 0.0
        for _ in range(cfg.epochs):
            order = torch.randperm(n, generator=self.generator)
            for start in range(0, n, cfg.batch_size):
                idx = order[start:start + cfg.batch_size]
                critic_loss = self.critic_step(r.obs[idx], returns[idx])
        return {"surrogate": base, "kl": kl, "step_fraction": accepted, "critic_loss": critic_loss}
