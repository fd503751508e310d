"""Progress of long work, one way: `ProgressLog.bar(total, desc)` per phase, `info(line)` between phases.

On a terminal a bar is tqdm's. Into a log file or a node's logger (`sink`) it is a line every `every_s`
seconds and one at the end, "[desc] n/total unit (p%), r unit/s, key=value ..., ETA 1m05s", the rate
measured over the last interval (so the ETA follows a slow phase, not a fast warm-up before it).
The learner's phases, `cugro collect` and the collector node report through it; the learner's worker
process turns the same calls into progress events (`runs/learn_job.ProgressSink`, a ProgressLog).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO


def is_main_process() -> bool:
    """Rank 0 (or no process group): the process that logs and writes checkpoints."""
    torch = sys.modules.get("torch")   # no torch imported: no process group either
    if torch is not None and torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank() == 0
    return True


def duration(seconds: float) -> str:
    """1m05s, 2h03m; '?' when unknown."""
    if not math.isfinite(seconds):
        return "?"
    seconds = int(seconds)
    return f"{seconds // 3600}h{seconds // 60 % 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"


class LineBar:
    """A bar written as log lines (tqdm's `update`, `set_postfix`, `close`, `n`, context manager)."""

    def __init__(self, total: int, desc: str, sink: Callable[[str], None], every_s: float, unit: str):
        self.total, self.desc, self.sink, self.every_s, self.unit = int(total), desc, sink, every_s, unit
        self.n = 0
        self.postfix: dict[str, Any] = {}
        self._last_time = time.perf_counter()
        self._last_n = 0
        self._closed = False

    def __enter__(self) -> LineBar:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        if time.perf_counter() - self._last_time >= self.every_s:
            self._write()

    def set_postfix(self, refresh: bool = True, **values: Any) -> None:
        self.postfix.update(values)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self.n > self._last_n or not self._last_n:
                self._write()

    def _write(self) -> None:
        now = time.perf_counter()
        rate = (self.n - self._last_n) / max(now - self._last_time, 1e-9)
        self._last_time, self._last_n = now, self.n
        eta = (self.total - self.n) / rate if rate > 0 else float("inf")
        shown = "".join(f", {k}={v:.4g}" if isinstance(v, float) else f", {k}={v}" for k, v in self.postfix.items())
        percent = f" ({100.0 * self.n / self.total:.0f}%)" if self.total > 0 else ""
        self.sink(f"[{self.desc}] {self.n}/{self.total} {self.unit}{percent}, {rate:.0f} {self.unit}/s{shown}, "
                  f"ETA {duration(eta) if self.n < self.total else '0m00s'}")


class ProgressLog:
    """A bar per phase and lines between phases; silent off rank 0 (and when not `enabled`).

    `bars`: "auto" (tqdm on a terminal, lines otherwise), "tqdm" or "lines"; `sink` (e.g. a node's
    logger) receives the lines instead of `stream`; `every_s`: seconds between lines of a bar.
    """

    def __init__(self, enabled: bool = True, stream: TextIO | None = None, sink: Callable[[str], None] | None = None,
                 bars: str = "auto", every_s: float = 30.0):
        if bars not in ("auto", "tqdm", "lines"):
            raise ValueError(f"bars must be auto, tqdm or lines, got {bars!r}")
        self.enabled = enabled and is_main_process()
        self.stream = stream or sys.stderr
        self.sink = sink or (lambda line: print(line, file=self.stream, flush=True))
        tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.tqdm_bars = bars == "tqdm" or (bars == "auto" and tty and sink is None)
        self.every_s = every_s
        self.metrics = None       # a core.metrics.Metrics while a run directory records them (rank 0 only)

    def scalar(self, tag: str, value: float, step: int) -> None:
        """A training loss or evaluation score for TensorBoard (only while `metrics` is set)."""
        if self.metrics is not None:
            self.metrics.scalar(tag, value, step)

    def bar(self, total: int, desc: str, unit: str = "it"):
        if self.tqdm_bars or not self.enabled:
            from tqdm import tqdm

            return tqdm(total=total, desc=desc, unit=unit, disable=not self.enabled, file=self.stream,
                        dynamic_ncols=True, leave=False, mininterval=1.0)
        return LineBar(total, desc, self.sink, self.every_s, unit)

    def info(self, message: str) -> None:
        if self.enabled:
            self.sink(message)
