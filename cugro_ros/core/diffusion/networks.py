"""The dense U-Net noise predictor eps_theta(x_t, t, c) of CuGRO / SfBC.

"Resembles U-Nets, with spatial convolutions changed to dense connections" (CuGRO appendix, Fig. 5;
the authors' `ScoreNet`): a Gaussian Fourier time embedding, a condition embedding, residual
dense blocks that add projected time and condition embeddings, a down path over `widths`, a middle
block, an up path with skip concatenation and an output Linear back to the data dimension.

Layout for widths (w_1, ..., w_L) (the reference is (512, 256, 128)):

    d_1 = B(x_t -> w_1),  d_j = B(d_{j-1} -> w_j)                  down path
    u_L = B(d_L -> w_L)                                             middle
    u_{j-1} = B([d_j, u_j] -> w_{j-1})  for j = L .. 2              up path with skips
    eps = Linear([d_1, u_1] -> data_dim)

    B(x): h = SiLU(W_1 x + b_1) + P_t(e_t) + P_c(e_c);  out = SiLU(W_2 h + b_2) + R x

with R = identity when the widths match, else a Linear. The per-block projections P_t = Linear(SiLU(.))
and P_c = Linear(SiLU(.)) of every block are stored as ONE Linear each (their weights concatenated):
mathematically the same as one Linear per block, but one matmul per network call instead of 2 L.
The condition part does not change during sampling, so `bind_condition` computes it once per sampling
run, and the time part is computed for a single row and broadcast (all candidates share the time).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn


@dataclass(frozen=True)
class DenseUNetConfig:
    """Widths and embeddings of the dense U-Net; the paper/reference values are the defaults."""

    widths: tuple[int, ...] = (512, 256, 128)
    embed_dim: int = 128        # size of the time and condition embeddings fed to the blocks
    fourier_features: int = 64  # Gaussian Fourier features of t (sin and cos halves)
    fourier_scale: float = 30.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        if not self.widths or any(w <= 0 for w in self.widths):
            raise ValueError(f"DenseUNetConfig.widths must be a non-empty list of positive ints, got {self.widths}")
        if self.embed_dim <= 0:
            raise ValueError(f"DenseUNetConfig.embed_dim must be positive, got {self.embed_dim}")
        if self.fourier_features <= 0 or self.fourier_features % 2:
            raise ValueError(
                f"DenseUNetConfig.fourier_features must be a positive even int, got {self.fourier_features}")

    @classmethod
    def from_any(cls, value: DenseUNetConfig | Mapping[str, Any] | None) -> DenseUNetConfig:
        """Accept a config, a plain mapping (from YAML/JSON) or None (defaults)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, Mapping):
            known = {f.name for f in fields(cls)}
            unknown = set(value) - known
            if unknown:
                raise ValueError(f"unknown DenseUNetConfig field(s) {sorted(unknown)}; known: {sorted(known)}")
            return cls(**dict(value))
        raise TypeError(f"expected DenseUNetConfig or mapping, got {type(value).__name__}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["widths"] = list(self.widths)
        return d


class GaussianFourierProjection(nn.Module):
    """[sin(2 pi W t), cos(2 pi W t)] with W ~ N(0, scale^2) fixed (a buffer: saved, never trained)."""

    def __init__(self, features: int, scale: float = 30.0) -> None:
        super().__init__()
        self.register_buffer("W", torch.randn(features // 2) * scale)

    def forward(self, t: Tensor) -> Tensor:
        proj = t[:, None] * self.W[None, :] * (2.0 * math.pi)
        return torch.cat([torch.sin(proj), torch.cos(proj)], dim=-1)


def residual_dense_block(x: Tensor, emb: Tensor, w1: Tensor, b1: Tensor, w2: Tensor, b2: Tensor,
                         out_dim: int, project_residual: bool) -> Tensor:
    """out = SiLU(W_2 (SiLU(W_1 x + b_1) + e) + b_2) + R x  (functional form: no module-call overhead).

    With `project_residual`, w1/b1 hold [W_1; R] stacked (2 out_dim rows); otherwise R = identity.
    """
    y = F.linear(x, w1, b1)
    if project_residual:
        y, residual = y[:, :out_dim], y[:, out_dim:]
    else:
        residual = x
    h = F.silu(y).add_(emb)                                    # SiLU(W_1 x + b_1) + e
    return F.silu(F.linear(h, w2, b2)).add_(residual)         # SiLU(W_2 h + b_2) + R x


class ResidualDenseBlock(nn.Module):
    """The parameters of one residual dense block; see `residual_dense_block` for the computation.

    When the widths differ, W_1 and the residual projection R read the same input, so they are stored
    stacked in one Linear (`dense1`, 2 out_dim outputs): one matmul instead of two.
    """

    def __init__(self, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.in_dim, self.out_dim = in_dim, out_dim
        self.project_residual = in_dim != out_dim
        self.dense1 = nn.Linear(in_dim, 2 * out_dim if self.project_residual else out_dim)  # [W_1; R]
        self.dense2 = nn.Linear(out_dim, out_dim)

    def weights(self) -> tuple:
        return (self.dense1.weight, self.dense1.bias, self.dense2.weight, self.dense2.bias, self.out_dim,
                self.project_residual)

    def forward(self, x: Tensor, emb: Tensor) -> Tensor:
        return residual_dense_block(x, emb, *self.weights())


class DenseUNet(nn.Module):
    """eps_theta(x_t, t, c): predicts the noise z of x_t = alpha_t x_0 + sigma_t z.

    Shapes: x_t (N, data_dim); t (N,), (1,) or a 0-d tensor; cond (N, cond_dim) or (1, cond_dim).
    Rows of size 1 broadcast over the batch.
    """

    def __init__(
        self,
        data_dim: int,
        cond_dim: int,
        widths: tuple[int, ...] | list[int] = (512, 256, 128),
        embed_dim: int = 128,
        fourier_scale: float = 30.0,
        fourier_features: int = 64,
    ) -> None:
        super().__init__()
        if data_dim <= 0 or cond_dim <= 0:
            raise ValueError(f"DenseUNet needs positive data_dim and cond_dim, got {data_dim}, {cond_dim}")
        self.config = DenseUNetConfig(tuple(widths), embed_dim, fourier_features, fourier_scale)
        self.data_dim, self.cond_dim = data_dim, cond_dim
        widths = self.config.widths
        # time: Gaussian Fourier features (fixed) -> Linear -> SiLU -> Linear
        self.time_embed = nn.Sequential(
            GaussianFourierProjection(fourier_features, fourier_scale),
            nn.Linear(fourier_features, embed_dim), nn.SiLU(), nn.Linear(embed_dim, embed_dim),
        )
        # condition: Linear + SiLU -> Linear
        self.cond_embed = nn.Sequential(nn.Linear(cond_dim, embed_dim), nn.SiLU(), nn.Linear(embed_dim, embed_dim))
        down_dims = [data_dim, *widths]
        self.down = nn.ModuleList(ResidualDenseBlock(i, o) for i, o in zip(down_dims[:-1], down_dims[1:], strict=True))
        self.middle = ResidualDenseBlock(widths[-1], widths[-1])
        # up block j maps [d_j, u_j] (2 w_j) -> w_{j-1}, from the deepest level up
        self.up = nn.ModuleList(ResidualDenseBlock(2 * widths[j], widths[j - 1]) for j in range(len(widths) - 1, 0, -1))
        self.out = nn.Linear(2 * widths[0], data_dim)
        blocks = [*self.down, self.middle, *self.up]
        self._emb_sizes = [b.out_dim for b in blocks]
        # all blocks' P_t (resp. P_c) in one Linear: per-block embedding = a slice of its output
        self.time_proj = nn.Linear(embed_dim, sum(self._emb_sizes))
        self.cond_proj = nn.Linear(embed_dim, sum(self._emb_sizes))
        # P_t(e_t) for the scalar times of sampling plans, reused across sampling runs; dropped as soon as
        # any time-path tensor is modified (optimizer step, load_state_dict: version bump) or replaced.
        self._time_cache: dict[float, Tensor] = {}
        self._time_cache_key: tuple = ()

    # -- the two halves of the per-block embedding -------------------------------------------
    def condition_projection(self, cond: Tensor) -> Tensor:
        """P_c(e_c) for all blocks, (N, sum widths); constant over a sampling run."""
        if cond.ndim != 2 or cond.shape[1] != self.cond_dim:
            raise ValueError(f"DenseUNet condition must be (N, {self.cond_dim}), got {tuple(cond.shape)}")
        return self.cond_proj(F.silu(self.cond_embed(cond)))

    def time_projection(self, t: Tensor) -> Tensor:
        """P_t(e_t) for all blocks, (N, sum widths) for t of shape (N,)."""
        return self.time_proj(F.silu(self.time_embed(t.reshape(-1).to(self.time_proj.weight.dtype))))

    def _weight_table(self) -> tuple:
        """Every block's tensors, gathered once per call / sampling run (the tensors, not copies: in-place
        optimizer updates are seen)."""
        return (tuple(b.weights() for b in self.down), self.middle.weights(), tuple(b.weights() for b in self.up),
                self.out.weight, self.out.bias)

    def _run(self, x: Tensor, emb: Tensor, table: tuple | None = None) -> Tensor:
        down, middle, up, w_out, b_out = table or self._weight_table()
        embs = emb.split(self._emb_sizes, dim=-1)
        skips = []
        h = x
        for i, w in enumerate(down):                                          # d_j = B(d_{j-1} -> w_j)
            h = residual_dense_block(h, embs[i], *w)
            skips.append(h)
        n_down = len(down)
        h = residual_dense_block(h, embs[n_down], *middle)                    # u_L = B(d_L -> w_L)
        for i, w in enumerate(up):                                            # u_{j-1} = B([d_j, u_j] -> w_{j-1})
            h = residual_dense_block(torch.cat([skips[-1 - i], h], dim=-1), embs[n_down + 1 + i], *w)
        return F.linear(torch.cat([skips[0], h], dim=-1), w_out, b_out)      # eps = Linear([d_1, u_1])

    def forward(self, x_t: Tensor, t: Tensor, cond: Tensor) -> Tensor:
        if x_t.ndim != 2 or x_t.shape[1] != self.data_dim:
            raise ValueError(f"DenseUNet input must be (N, {self.data_dim}), got {tuple(x_t.shape)}")
        emb = self.time_projection(torch.as_tensor(t)) + self.condition_projection(cond)
        return self._run(x_t, emb)

    def bind_condition(self, cond: Tensor, repeat: int = 1) -> Callable[[Tensor, float], Tensor]:
        """eps(x, t) for a fixed condition and a scalar time shared by all rows (what the samplers call).

        The condition projection is computed once here; with `repeat` > 1 each condition row serves
        `repeat` consecutive samples (row i -> samples i*repeat .. (i+1)*repeat - 1). A single row
        broadcasts to any batch size.
        """
        c = self.condition_projection(cond)
        if repeat > 1 and c.shape[0] > 1:
            c = c.repeat_interleave(repeat, dim=0)

        table = self._weight_table()
        if torch.is_grad_enabled():  # differentiating through sampling: no caching
            return lambda x, t: self._run(x, self.time_projection(self._time_row(t)) + c, table)
        cache = self._synced_time_cache()  # checked once per run: the weights do not change during a run

        def eps_fn(x: Tensor, t: float) -> Tensor:
            proj = cache.get(t)
            if proj is None:
                proj = self._cache_time(cache, t)
            return self._run(x, proj + c, table)

        return eps_fn

    def _time_state(self) -> tuple:
        tensors = [*self.time_embed.parameters(), *self.time_embed.buffers(), *self.time_proj.parameters()]
        return tuple((p.data_ptr(), p._version, p.dtype) for p in tensors)

    def _time_row(self, t: float) -> Tensor:
        weight = self.time_proj.weight
        return torch.full((1,), float(t), dtype=weight.dtype, device=weight.device)

    def _synced_time_cache(self) -> dict[float, Tensor]:
        state = self._time_state()
        if state != self._time_cache_key:
            self._time_cache.clear()
            self._time_cache_key = state
        return self._time_cache

    def _cache_time(self, cache: dict[float, Tensor], t: float, cache_size: int = 4096) -> Tensor:
        proj = self.time_projection(self._time_row(t))
        if len(cache) >= cache_size:
            cache.clear()
        cache[t] = proj
        return proj
