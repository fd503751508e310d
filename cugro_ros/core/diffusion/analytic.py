"""An exact noise predictor for Gaussian-mixture data: ground truth for testing and timing the samplers.

For p_0 = sum_k w_k N(mu_k, diag(s_k^2)), the VP-noised marginal is p_t = sum_k w_k N(alpha_t mu_k, diag(v_k)),
v_k = alpha_t^2 s_k^2 + sigma_t^2, so with responsibilities r_k(x) = softmax_k(log w_k + log N(x; alpha_t mu_k, v_k)):

    score(x, t) = -sum_k r_k(x) (x - alpha_t mu_k) / v_k,      eps*(x, t) = -sigma_t score(x, t)

which is the minimiser of the DSM loss: a network that learned perfectly would output exactly this.
A conditional version holds one mixture per condition class (the condition is one-hot, argmax picks it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from cugro_ros.core.diffusion.schedule import VPSchedule


class GaussianMixtureDenoiser:
    """eps*(x_t, t, cond) for C mixtures of K diagonal Gaussians in D dims.

    weights (C, K), means (C, K, D), stds (C, K, D); a 1-D/2-D input without the class axis means C = 1.
    """

    def __init__(self, weights: Sequence | Tensor, means: Sequence | Tensor, stds: Sequence | Tensor,
                 schedule: VPSchedule | None = None) -> None:
        w = torch.as_tensor(weights, dtype=torch.float64)
        mu = torch.as_tensor(means, dtype=torch.float64)
        sd = torch.as_tensor(stds, dtype=torch.float64)
        if w.ndim == 1:
            w, mu, sd = w[None], mu[None], sd[None]
        if mu.ndim == 2:  # (C, K) scalars -> D = 1
            mu, sd = mu[..., None], sd[..., None]
        if mu.shape != sd.shape or mu.shape[:2] != w.shape or torch.any(sd <= 0) or torch.any(w <= 0):
            raise ValueError(f"GaussianMixtureDenoiser: bad shapes/values w {tuple(w.shape)}, mu {tuple(mu.shape)}, "
                             f"s {tuple(sd.shape)}")
        self.weights, self.means, self.stds = w / w.sum(dim=1, keepdim=True), mu, sd
        self.schedule = schedule or VPSchedule()
        self.num_classes, self.num_components, self.dim = mu.shape

    def __call__(self, x_t: Tensor, t: Tensor, cond: Tensor | None = None) -> Tensor:
        n = x_t.shape[0]
        cls = torch.zeros(n, dtype=torch.long) if cond is None else cond.argmax(dim=1).cpu()
        if cond is not None and cls.shape[0] == 1 and n > 1:
            cls = cls.expand(n)
        x = x_t.to(torch.float64).cpu()[:, None, :]                           # (N, 1, D)
        t = torch.as_tensor(t, dtype=torch.float64).reshape(-1).expand(n)
        alpha, sigma = self.schedule.alpha(t)[:, None, None], self.schedule.sigma(t)[:, None, None]
        mu, sd, w = self.means[cls], self.stds[cls], self.weights[cls]     # (N, K, D), (N, K)
        var = alpha**2 * sd**2 + sigma**2                                    # v_k = alpha^2 s_k^2 + sigma^2
        diff = x - alpha * mu
        log_n = -0.5 * ((diff**2 / var) + torch.log(2 * math.pi * var)).sum(dim=2)
        r = torch.softmax(torch.log(w) + log_n, dim=1)                       # responsibilities r_k(x)
        eps = sigma[:, :, 0] * (r[:, :, None] * diff / var).sum(dim=1)       # eps* = sigma sum_k r_k (x - a mu)/v
        return eps.to(dtype=x_t.dtype, device=x_t.device)

    def sample_data(self, n: int, cls: int = 0, generator: torch.Generator | None = None) -> Tensor:
        """Exact samples of p_0 for class `cls`, (n, D) float64."""
        comp = torch.multinomial(self.weights[cls], n, replacement=True, generator=generator)
        z = torch.randn(n, self.dim, generator=generator, dtype=torch.float64)
        return self.means[cls][comp] + self.stds[cls][comp] * z

    def moments(self, cls: int = 0) -> tuple[Tensor, Tensor]:
        """Exact mean and std (per dimension) of class `cls`."""
        w, mu, sd = self.weights[cls][:, None], self.means[cls], self.stds[cls]
        mean = (w * mu).sum(dim=0)
        second = (w * (sd**2 + mu**2)).sum(dim=0)
        return mean, torch.sqrt(second - mean**2)
