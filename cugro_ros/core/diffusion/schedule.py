"""The VP-SDE noise schedule with a linear beta(t) (Song et al. 2021; DPM-Solver's `NoiseScheduleVP('linear')`).

q(x_t | x_0) = N(alpha_t x_0, sigma_t^2 I), t in [t_eps, 1]:

    log alpha_t = -t^2 (beta_max - beta_min) / 4 - t beta_min / 2
    sigma_t     = sqrt(1 - alpha_t^2)
    lambda_t    = log(alpha_t / sigma_t)            (half log-SNR, DPM-Solver's lambda)

Every method takes a tensor (or a float) of times and returns a tensor of the same shape; the
samplers call them once per sampling plan in float64 and keep the coefficients as Python floats.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


def _as_tensor(t: Tensor | float) -> Tensor:
    return t if isinstance(t, Tensor) else torch.as_tensor(t, dtype=torch.float64)


@dataclass(frozen=True)
class VPSchedule:
    beta_min: float = 0.1
    beta_max: float = 20.0
    t_eps: float = 1e-5  # smallest training time: t ~ U(t_eps, 1)

    def __post_init__(self) -> None:
        if not (0.0 <= self.beta_min < self.beta_max):
            raise ValueError(f"VPSchedule needs 0 <= beta_min < beta_max, got {self.beta_min}, {self.beta_max}")
        if not (0.0 < self.t_eps < 1.0):
            raise ValueError(f"VPSchedule.t_eps must be in (0, 1), got {self.t_eps}")

    def log_alpha(self, t: Tensor | float) -> Tensor:
        t = _as_tensor(t)
        # log alpha_t = -t^2 (beta_max - beta_min) / 4 - t beta_min / 2
        return -0.25 * t**2 * (self.beta_max - self.beta_min) - 0.5 * t * self.beta_min

    def alpha(self, t: Tensor | float) -> Tensor:
        return torch.exp(self.log_alpha(t))

    def sigma(self, t: Tensor | float) -> Tensor:
        # sigma_t = sqrt(1 - alpha_t^2), written with expm1 so small t keeps its precision
        return torch.sqrt(-torch.expm1(2.0 * self.log_alpha(t)))

    def log_snr(self, t: Tensor | float) -> Tensor:
        """lambda_t = log alpha_t - log sigma_t."""
        log_alpha = self.log_alpha(t)
        return log_alpha - 0.5 * torch.log(-torch.expm1(2.0 * log_alpha))

    def t_from_lambda(self, lam: Tensor | float) -> Tensor:
        """Inverse of `log_snr`: the t in [0, 1] with lambda_t = lam.

        log alpha = -softplus(-2 lam) / 2, so (beta_max - beta_min) t^2 + 2 beta_min t - 2 softplus(-2 lam) = 0;
        the positive root, written without cancellation as in DPM-Solver's `inverse_lambda`.
        """
        lam = _as_tensor(lam)
        d_beta = self.beta_max - self.beta_min
        tmp = 2.0 * d_beta * torch.logaddexp(-2.0 * lam, torch.zeros_like(lam))
        delta = self.beta_min**2 + tmp
        return tmp / (torch.sqrt(delta) + self.beta_min) / d_beta
