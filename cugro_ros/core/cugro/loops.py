"""Training-loop pieces kept apart so that they can run data-parallel later (torch.distributed).

- `IndexSampler`: which rows go into each minibatch. Every rank builds the same seeded permutation
  and takes its own slice of each global batch, so sharding by rank is a constructor argument.
- `fit`: the gradient-step loop over a `loss_fn(indices) -> loss`. The model and the data live in
  the closure; `fit` only sees indices, the parameters and the optimiser settings. Under DDP
  (distributed.py) the closure's loss is a DistributedDataParallel forward, whose backward
  all-reduces the gradients; `fit` only averages the logged loss over the ranks and counts the
  samples of all of them.
"""

from __future__ import annotations

import math
import resource
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from cugro_ros.core.progress import ProgressLog

if TYPE_CHECKING:
    from cugro_ros.core.cugro.distributed import DistContext


class IndexSampler:
    """Minibatch indices over [0, n): epoch-wise random permutations, uniform over the rows.

    `rank`/`world_size` shard each global batch of `batch_size * world_size` rows; with the defaults
    (one process) a batch is simply the next `batch_size` rows of the current permutation. A batch
    that runs past the end of a permutation continues in the next one, so every batch is full.
    """

    def __init__(self, n: int, batch_size: int, seed: int, rank: int = 0, world_size: int = 1):
        if n < 1:
            raise ValueError("IndexSampler needs at least one row")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} is not in [0, world_size={world_size})")
        self.n, self.batch_size, self.rank, self.world_size = n, batch_size, rank, world_size
        self.generator = torch.Generator().manual_seed(int(seed))
        self._perm = torch.randperm(n, generator=self.generator)
        self._at = 0
        self.epochs = 0

    def _take(self, count: int) -> Tensor:
        parts, need = [], count
        while need > 0:
            if self._at >= self.n:
                self._perm = torch.randperm(self.n, generator=self.generator)
                self._at = 0
                self.epochs += 1
            chunk = self._perm[self._at:self._at + need]
            self._at += len(chunk)
            need -= len(chunk)
            parts.append(chunk)
        return torch.cat(parts)

    def next(self) -> Tensor:
        global_batch = self._take(self.batch_size * self.world_size)
        return global_batch[self.rank * self.batch_size:(self.rank + 1) * self.batch_size]


def steps_for(steps: int, epochs: float | None, rows: int, batch_size: int) -> int:
    """Gradient steps of a phase: `epochs` passes over `rows` if given, else `steps`."""
    if epochs is None:
        return int(steps)
    return max(1, math.ceil(epochs * rows / batch_size))


# --------------------------------------------------------------------------------------------
# Memory


def _status_kb(name: str) -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(name + ":"):
                    return float(line.split()[1])
    except OSError:
        return None
    return None


def reset_peak_memory() -> bool:
    """Reset the kernel's peak-RSS mark (Linux: write 5 to /proc/self/clear_refs); False if unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def peak_memory_mb(since_reset: bool) -> float:
    """Peak resident memory in MiB: since the last `reset_peak_memory` (VmHWM) or of the whole process."""
    if since_reset:
        hwm = _status_kb("VmHWM")
        if hwm is not None:
            return hwm / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports KiB


@dataclass
class FitStats:
    steps: int = 0
    samples: int = 0
    seconds: float = 0.0
    final_loss: float = float("nan")
    losses: list[float] = field(default_factory=list)  # mean loss per logging window

    @property
    def samples_per_s(self) -> float:
        return self.samples / self.seconds if self.seconds > 0 else float("nan")

    def to_dict(self) -> dict:
        return {"steps": self.steps, "samples": self.samples, "seconds": round(self.seconds, 3),
                "samples_per_s": round(self.samples_per_s, 1) if self.seconds > 0 else None,
                "final_loss": self.final_loss, "losses": self.losses}


StepFn = Callable[[], tuple[Tensor, int]]


def fit(step_fn: StepFn, params: Iterable[torch.nn.Parameter], steps: int, lr: float, grad_clip: float,
        desc: str, log: ProgressLog, log_every: int = 50, dist: DistContext | None = None,
        tag: str | None = None, ema: float = 0.0) -> FitStats:
    """`steps` Adam steps; `step_fn()` draws its batch (from its `IndexSampler`s) and returns (loss, rows).

    `ema` > 0: keep w_ema <- ema * w_ema + (1 - ema) * w after every step (from the first weights) and
    leave the parameters at w_ema when done, the average of the last ~1 / (1 - ema) iterates rather
    than the last one. Every rank holds the same weights, so every rank holds the same average.

    `dist`: the job's ranks (data-parallel): `rows` are this rank's, every rank computes as many.
    `tag`: the TensorBoard tag prefix of the windowed loss (`<tag>/loss`, step = optimiser step).
    """
    world = dist.world_size if dist is not None else 1
    params = [p for p in params if p.requires_grad]
    stats = FitStats()
    if steps <= 0:
        return stats
    optimizer = torch.optim.Adam(params, lr=lr)
    average = [p.detach().clone() for p in params] if ema > 0 else None
    window, window_n = 0.0, 0
    start = time.perf_counter()
    with log.bar(steps, desc) as bar:
        for step in range(steps):
            loss, rows = step_fn()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            # (data-parallel: DDP's hooks have all-reduced the gradients by now: the global batch's mean)
            if grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(params, max_norm=grad_clip)
            optimizer.step()
            if average is not None:
                with torch.no_grad():
                    torch._foreach_lerp_(average, params, 1.0 - ema)
            window += float(loss.detach())
            window_n += 1
            stats.samples += rows * world
            if window_n == log_every or step == steps - 1:
                mean = window / window_n
                if dist is not None:
                    mean = dist.mean(mean)   # equal shards: the mean of the ranks' means is the global batch's
                stats.losses.append(mean)
                if tag is not None:
                    log.scalar(f"{tag}/loss", mean, step + 1)
                bar.set_postfix(loss=f"{mean:.4f}", refresh=False)
                bar.update(window_n)
                window, window_n = 0.0, 0
    if average is not None:
        with torch.no_grad():
            for p, a in zip(params, average, strict=True):
                p.copy_(a)
    stats.steps = steps
    stats.seconds = time.perf_counter() - start
    stats.final_loss = stats.losses[-1]
    return stats
