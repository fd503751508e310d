"""Denoising score matching in noise-prediction form (Ho et al. 2020; Song et al. 2021).

    t ~ U(t_eps, 1),  z ~ N(0, I),  x_t = alpha_t x_0 + sigma_t z
    L(theta) = E_batch [ sum_dims (eps_theta(x_t, t, c) - z)^2 ]

The squared error is SUMMED over data dimensions and AVERAGED over the batch, as the reference
(`torch.mean(torch.sum((score * std + z) ** 2, dim=1))` in score_sde / SfBC / CuGRO, whose network output
divided by sigma is the score, i.e. -eps). So a network that outputs zeros has loss ~ data_dim, and the
loss scale (hence the useful learning rate) matches the reference's.

`target(x_t, t, alpha_t, z)` replaces the regression target z row by row (ours: `distill`, the frozen
previous model's noise prediction on replayed rows; docs/learner.md, "Distilling the replayed rows").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from cugro_ros.core.diffusion.schedule import VPSchedule

# target(x_t, t, alpha_t, z) -> the rows' regression targets (N, data_dim)
NoiseTarget = Callable[[Tensor, Tensor, Tensor, Tensor], Tensor]


def noise_prediction_loss(
    model: Any,
    schedule: VPSchedule,
    x0: Tensor,
    cond: Tensor | None,
    generator: torch.Generator | None = None,
    shard: tuple[int, int] = (0, 1),
    target: NoiseTarget | None = None,
) -> Tensor:
    """The scalar DSM loss of `model(x_t, t, cond) -> eps` on the clean batch x0 (N, data_dim).

    `shard = (rank, world_size)`: x0 is rows [rank N, (rank + 1) N) of a global batch of world_size N
    rows (data-parallel training). t and z are drawn for the whole global batch and this shard's rows
    are kept, so the generator advances as in one process and each row gets the noise it would get there.
    """
    if x0.ndim != 2:
        raise ValueError(f"noise_prediction_loss expects x0 of shape (N, data_dim), got {tuple(x0.shape)}")
    n = x0.shape[0]
    rank, world = shard
    rows = slice(rank * n, (rank + 1) * n)
    # t ~ U(t_eps, 1)
    u = torch.rand(n * world, generator=generator, dtype=x0.dtype, device=x0.device)[rows]
    t = u * (1.0 - schedule.t_eps) + schedule.t_eps
    z = torch.randn((n * world, x0.shape[1]), generator=generator, dtype=x0.dtype, device=x0.device)[rows]
    alpha_t, sigma_t = schedule.alpha(t)[:, None], schedule.sigma(t)[:, None]
    x_t = alpha_t * x0 + sigma_t * z                       # x_t = alpha_t x_0 + sigma_t z
    eps = model(x_t, t, cond)
    if target is not None:
        z = target(x_t, t, alpha_t, z)
    return ((eps - z) ** 2).sum(dim=1).mean()              # mean_batch sum_dims ||eps - z||^2
