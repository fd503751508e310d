"""Teacher targets for a diffusion model's replayed rows (ours: `behavior.distill` / `state.distill`;
docs/learner.md, "Distilling the replayed rows").

Generative replay trains the new model on pseudo rows x_hat drawn from the frozen previous model. The
DSM target of such a row is the noise z drawn for it: an unbiased but noisy estimate of what the
previous model itself predicts at (x_t, t). `distill` regresses the pseudo rows onto that prediction:

    L = mean_batch sum_dims || eps_theta(x_t, t, c) - y ||^2,
    y = z                                on real rows (the paper's DSM target),
    y = eps_old(s x_t + alpha_t b, t, c') / s   on pseudo rows,

where the previous model saw its rows in its own frame, x' = s x + b per dimension (the affine map
between the two frames' min-max normalisations; s = 1, b = 0 where the frames agree) and c' is the
row's condition in that frame. x_t' = s x_t + alpha_t b = alpha_t x' + sigma_t (s z), so the old noise
estimate divided by s estimates z (exact when the frames agree, as they do for every per-task frame).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from cugro_ros.core.diffusion.loss import NoiseTarget
from cugro_ros.core.normalize import MinMaxNormalizer


def frozen_copy(net: nn.Module) -> nn.Module:
    """A copy of `net` that no optimiser step changes: eval mode, no gradients."""
    frozen = copy.deepcopy(net).eval()
    frozen.requires_grad_(False)
    return frozen


def frame_map(new: MinMaxNormalizer, old: MinMaxNormalizer, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(s, b) with old.normalize(new.denormalize(x)) = s x + b per dimension (both maps are affine)."""
    b = old.normalize(new.denormalize(np.zeros((1, dim))))[0]
    s = old.normalize(new.denormalize(np.ones((1, dim))))[0] - b
    return s, b


@dataclass
class TeacherTargets:
    """The frozen previous network and, per training row, whether it is replayed and how the teacher sees it."""

    net: nn.Module     # frozen_copy of the previous model's noise predictor
    pseudo: Tensor     # (N,) bool: the row is replayed (teacher target) or real (DSM target z)
    cond: Tensor       # (N, C): the row's condition in the teacher's frame (unused on real rows)
    scale: Tensor      # (N, D): s of the row's frame map
    offset: Tensor     # (N, D): b of the row's frame map

    def __post_init__(self) -> None:
        n = self.pseudo.shape[0]
        for name in ("cond", "scale", "offset"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(f"TeacherTargets: {name} has {getattr(self, name).shape[0]} rows, pseudo {n}")

    @property
    def rows(self) -> int:
        return int(self.pseudo.sum())

    def for_rows(self, idx: Tensor) -> NoiseTarget:
        """The target function of the batch `idx` (the rows of the training tensors, in batch order)."""
        mask = self.pseudo[idx]
        rows = idx[mask]

        def target(x_t: Tensor, t: Tensor, alpha_t: Tensor, z: Tensor) -> Tensor:
            if rows.numel() == 0:
                return z
            s, b = self.scale[rows], self.offset[rows]
            with torch.no_grad():   # y = eps_old(s x_t + alpha_t b, t, c') / s
                eps_old = self.net(s * x_t[mask] + alpha_t[mask] * b, t[mask], self.cond[rows]) / s
            y = z.clone()
            y[mask] = eps_old.to(z.dtype)
            return y

        return target
