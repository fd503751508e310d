"""Data-parallel training with torch.distributed, as torchrun starts it (docs/scale-out.md).

    torchrun --nproc_per_node 2 -m cugro_ros.cli train D0.mcap D1.mcap --config cpu --out runs/x

Every rank runs the same program on the same datasets; what differs is only which rows of each batch
it computes. The pieces, used by the learner and the trainer:

- `init_distributed(config)`: joins the process group torchrun describes in the environment (RANK,
  WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT), backend `nccl` on CUDA (each rank on
  cuda:LOCAL_RANK) and `gloo` on CPU, with `distributed.timeout_s` on every collective. Without
  torchrun (WORLD_SIZE unset or 1) it does nothing and everything runs as one process.
- `DistContext`: rank, world size and the few collectives the learner needs (barrier, mean, row
  gather, a same-on-every-rank check), all no-ops in one process.
- `batch_plan`: the global batch, the rows per rank and the scaled learning rate of one phase.
- `DistContext.data_parallel(module)`: the model wrapped in DistributedDataParallel, called as
  `run(fn, *args)` = `fn(module, *args)` so that a whole loss (the diffusion loss, or the critic's
  real + distillation terms) is one DDP forward and its backward all-reduces the gradients.
- `sample_states` / `sample_actions`: pseudo-data generation split across ranks. Every rank draws the
  initial noise of the whole generation batch from the shared seeded generator (so the generator
  advances exactly as in one process), solves the probability-flow ODE for its contiguous share of the
  rows, and the shares are all-gathered, so every rank holds the same union.

Why a 2-rank run equals a 1-process run with the same global batch (docs/scale-out.md, "Determinism"):
each rank builds the same seeded permutation and takes its slice of each global batch
(`IndexSampler(rank, world_size)`), draws the diffusion t and z of the whole global batch and keeps
its rows (`loss(shard=...)`), averages its loss over its rows; DDP averages the gradients over the
ranks, which is the mean over the global batch. Equal up to float summation order, not bit for bit.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor, nn

if TYPE_CHECKING:
    from cugro_ros.core.cugro.config import CuGROConfig, DistributedConfig
    from cugro_ros.core.diffusion.models import BehaviorModel, StateModel

TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


class DistributedError(ValueError):
    """The distributed setup cannot work (environment, batch sizes, ranks that disagree)."""


# --------------------------------------------------------------------------------------------
# Joining the process group


def init_distributed(config: CuGROConfig) -> DistContext:
    """Join torchrun's process group (a no-op in a plain process); the context of this rank."""
    if dist.is_available() and dist.is_initialized():
        return DistContext.current()
    world = int(os.environ.get("WORLD_SIZE", "1") or 1)
    if world <= 1:
        return DistContext()
    if not dist.is_available():
        raise DistributedError("WORLD_SIZE > 1 but this torch build has no torch.distributed")
    missing = [v for v in TORCHRUN_VARIABLES if not os.environ.get(v)]
    if missing:
        raise DistributedError(f"WORLD_SIZE={world} but {', '.join(missing)} not set: start the job with torchrun "
                               f"(docs/scale-out.md)")
    d = config.distributed
    cuda = config.device.startswith("cuda")
    backend = d.backend if d.backend != "auto" else ("nccl" if cuda else "gloo")
    if backend == "nccl" and not cuda:
        raise DistributedError(f"distributed.backend nccl needs device cuda, the config has device {config.device!r}")
    local_rank = int(os.environ["LOCAL_RANK"])
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", "1") or 1)
    if cuda:
        if not torch.cuda.is_available():
            raise DistributedError(f"config device {config.device!r} but CUDA is not available on rank "
                                   f"{os.environ['RANK']}")
        if config.device != "cuda" and local_world > 1:
            raise DistributedError(f"config device {config.device!r} names one GPU for {local_world} ranks on this "
                                   f"host: use device 'cuda' (each rank takes cuda:LOCAL_RANK)")
        if config.device == "cuda":
            if local_rank >= torch.cuda.device_count():
                raise DistributedError(f"LOCAL_RANK {local_rank} but only {torch.cuda.device_count()} GPU(s) "
                                       f"on this host: --nproc_per_node must not exceed the GPUs")
            torch.cuda.set_device(local_rank)
    timeout = timedelta(seconds=d.timeout_s)
    restart = os.environ.get("TORCHELASTIC_RESTART_COUNT")
    if restart is not None and os.environ.get("TORCHELASTIC_USE_AGENT_STORE") == "True":
        # torchrun's agent hosts the store and keeps it over restarts (--max-restarts), and env:// adds no
        # per-attempt prefix (torch 2.13): a restarted gloo group then read the dead attempt's addresses and
        # failed to connect. One key prefix per attempt.
        store = dist.TCPStore(os.environ["MASTER_ADDR"], int(os.environ["MASTER_PORT"]), world, is_master=False,
                              timeout=timeout)
        dist.init_process_group(backend, store=dist.PrefixStore(f"cugro/attempt_{restart}", store),
                                rank=int(os.environ["RANK"]), world_size=world, timeout=timeout)
    else:
        dist.init_process_group(backend, timeout=timeout)
    ctx = DistContext.current()
    check_batches(config, ctx.world_size)   # before any data is loaded
    return ctx


def shutdown_distributed() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def report_failure(exc: BaseException) -> None:
    """Hand a handled error to torchrun's error file, so its failure summary names it (no-op elsewhere)."""
    if os.environ.get("TORCHELASTIC_ERROR_FILE"):
        from torch.distributed.elastic.multiprocessing.errors import get_error_handler

        get_error_handler().record_exception(exc)


# --------------------------------------------------------------------------------------------
# This rank


@dataclass(frozen=True)
class DistContext:
    """Where this process stands in the job; world_size 1 (the default) is a plain process."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str = ""

    @classmethod
    def current(cls) -> DistContext:
        if not (dist.is_available() and dist.is_initialized()):
            return cls()
        return cls(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", dist.get_rank())),
                   str(dist.get_backend()))

    @property
    def active(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def shard(self) -> tuple[int, int]:
        return self.rank, self.world_size

    @property
    def label(self) -> str:
        """'rank 1/2' (empty in a plain process), for messages."""
        return f"rank {self.rank}/{self.world_size}" if self.active else ""

    def _device(self) -> torch.device:
        # nccl moves CUDA tensors only; gloo CPU tensors.
        return torch.device("cuda", torch.cuda.current_device()) if self.backend == "nccl" else torch.device("cpu")

    # -- collectives (every rank must call them in the same order) -------------------------------
    def barrier(self) -> None:
        if self.active:
            dist.barrier()

    def mean(self, value: float) -> float:
        """The mean of `value` over the ranks."""
        if not self.active:
            return value
        t = torch.tensor([value], dtype=torch.float64, device=self._device())
        dist.all_reduce(t)
        return float(t.item()) / self.world_size

    def share(self, n: int) -> slice:
        """This rank's contiguous share of n rows (sizes differ by at most one, lower ranks first)."""
        base, extra = divmod(n, self.world_size)
        start = self.rank * base + min(self.rank, extra)
        return slice(start, start + base + (1 if self.rank < extra else 0))

    def gather_rows(self, local: Tensor, n: int) -> Tensor:
        """All ranks' shares (`share(n)` rows each) concatenated in rank order: the n rows, on every rank."""
        if not self.active:
            return local
        sizes = [DistContext(r, self.world_size).share(n) for r in range(self.world_size)]
        width = max(s.stop - s.start for s in sizes)
        device = self._device()
        padded = torch.zeros((width, *local.shape[1:]), dtype=local.dtype, device=device)
        padded[:len(local)] = local.to(device)
        parts = [torch.empty_like(padded) for _ in range(self.world_size)]
        dist.all_gather(parts, padded)
        return torch.cat([p[:s.stop - s.start] for p, s in zip(parts, sizes, strict=True)]).to(local.device)

    def check_same(self, text: str, what: str) -> None:
        """Raise on every rank unless `text` is the same on all of them (datasets, run directory)."""
        if not self.active:
            return
        digest = np.frombuffer(hashlib.sha256(text.encode()).digest(), dtype="<i8").copy()
        mine = torch.as_tensor(digest, device=self._device())
        parts = [torch.empty_like(mine) for _ in range(self.world_size)]
        dist.all_gather(parts, mine)
        differ = [r for r, p in enumerate(parts) if not torch.equal(p, parts[0])]
        if differ:
            raise DistributedError(f"{what} on rank(s) {differ} differ from rank 0's")

    # -- data-parallel models -------------------------------------------------------------------
    def data_parallel(self, module: nn.Module, find_unused_parameters: bool = False) -> Callable[..., Tensor]:
        """`run(fn, *args)` computing `fn(module, *args)`: under DDP when the job has several ranks.

        Building the DDP wrapper broadcasts rank 0's parameters and checks that every rank has the same
        parameter shapes. Build one per training phase (the critic gains a head per task).
        `find_unused_parameters`: some parameters (other tasks' critic heads) get no gradient.
        """
        if not self.active:
            return lambda fn, *args, **kwargs: fn(module, *args, **kwargs)
        return nn.parallel.DistributedDataParallel(_Forward(module), find_unused_parameters=find_unused_parameters,
                                                   **_no_buffer_sync())


def _no_buffer_sync() -> dict[str, bool]:
    """The buffers (fixed Fourier features) are equal on every rank: no broadcast before each forward.
    Newer torch spells it `forward_sync_buffers` (deprecating `broadcast_buffers`), older ones only the latter."""
    params = inspect.signature(nn.parallel.DistributedDataParallel.__init__).parameters
    return {"forward_sync_buffers": False} if "forward_sync_buffers" in params else {"broadcast_buffers": False}


class _Forward(nn.Module):
    """A module whose forward is `fn(module, *args)`: one DDP forward for a whole loss."""

    def __init__(self, module: nn.Module):
        super().__init__()
        self.module = module

    def forward(self, fn: Callable[..., Tensor], *args: Any, **kwargs: Any) -> Tensor:
        return fn(self.module, *args, **kwargs)


# --------------------------------------------------------------------------------------------
# Batches and learning rates


@dataclass(frozen=True)
class BatchPlan:
    global_batch: int    # rows per gradient step, over all ranks
    per_rank: int        # rows each rank draws
    lr: float            # the phase's learning rate after scaling


def batch_plan(batch_size: int, lr: float, cfg: DistributedConfig, world_size: int,
               key: str = "batch_size") -> BatchPlan:
    """`batch_size` (config `key`) read as `cfg.batch_mode` says; lr x (global / batch_size)^p (`cfg.lr_scaling`)."""
    if cfg.batch_mode == "global":
        if batch_size % world_size:
            raise DistributedError(f"{key}={batch_size} is the global batch (distributed.batch_mode: global) and "
                                   f"must be divisible by the world size {world_size}")
        per_rank, global_batch = batch_size // world_size, batch_size
    else:
        per_rank, global_batch = batch_size, batch_size * world_size
    factor = global_batch / batch_size
    power = {"none": 0.0, "linear": 1.0, "sqrt": 0.5}[cfg.lr_scaling]
    return BatchPlan(global_batch, per_rank, lr * math.pow(factor, power))


def check_batches(config: CuGROConfig, world_size: int) -> None:
    """Every batch size of the config fits the world size (raises DistributedError naming the key)."""
    d = config.distributed
    batch_plan(config.behavior.batch_size, config.behavior.lr, d, world_size, "behavior.batch_size")
    batch_plan(config.state.batch_size, config.state.lr, d, world_size, "state.batch_size")
    batch_plan(config.critic.batch_size, config.critic.lr, d, world_size, "critic.batch_size")
    if config.critic.pseudo_batch_size is not None:
        batch_plan(config.critic.pseudo_batch_size, config.critic.lr, d, world_size, "critic.pseudo_batch_size")


# --------------------------------------------------------------------------------------------
# Pseudo-data generation split across ranks


def _solve_share(ctx: DistContext, net: nn.Module, schedule, cond: Tensor, n: int, data_dim: int, solver: str,
                 steps: int, generator: torch.Generator) -> Tensor:
    """n samples as `samplers.sample` draws them, each rank solving `share(n)` of the rows, gathered."""
    from cugro_ros.core.diffusion.samplers import sample

    param = next(net.parameters())
    noise = torch.randn(n, data_dim, generator=generator, dtype=param.dtype, device=param.device)  # x_1, all rows
    rows = ctx.share(n)
    count = rows.stop - rows.start
    if count == 0:
        local = noise[:0]
    else:
        local_cond = cond if cond.shape[0] == 1 else cond[rows]
        local = sample(net, schedule, local_cond, count, data_dim, solver, steps, generator=None, noise=noise[rows])
    return ctx.gather_rows(local, n)


def sample_states(ctx: DistContext, model: StateModel, task: int, n: int, steps: int, solver: str,
                  generator: torch.Generator) -> Tensor:
    """`model.sample(task, n, ...)`, its rows split across the ranks (the same n rows on every rank)."""
    if not ctx.active:
        return model.sample(task, n, steps=steps, solver=solver, generator=generator)
    with torch.no_grad():
        return _solve_share(ctx, model.net, model.schedule, model.task_condition(int(task)), n, model.state_dim,
                            solver, steps, generator)


def sample_actions(ctx: DistContext, model: BehaviorModel, states: Tensor, steps: int, solver: str,
                   generator: torch.Generator, task_ids: Tensor | int | None = None) -> Tensor:
    """`model.sample(states, ...)` (one action per state), its rows split across the ranks."""
    if not ctx.active:
        return model.sample(states, steps=steps, solver=solver, generator=generator, task_ids=task_ids)
    with torch.no_grad():
        return _solve_share(ctx, model.net, model.schedule, model.condition(states, task_ids), len(states),
                            model.action_dim, solver, steps, generator)
