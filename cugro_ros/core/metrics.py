"""Scalars of a run while it goes: every training phase's loss and every evaluation row, as
TensorBoard event files under the run directory (`tensorboard --logdir RUN_DIR`), and kept in
memory for the PNG loss curves written at the end.

    metrics = Metrics.open(run_dir / "tensorboard")      # Metrics.off() writes nothing
    metrics.scalar("task_00/behavior/loss", 0.71, step=50)
    metrics.close()

Tags: `task_NN/<phase>/loss` (step = optimiser step of that phase) and `eval/task_NN/score`
(step = the position of the checkpoint evaluated: the score matrix one row per step). The writer is
the `tensorboard` package's, through torch's `SummaryWriter`.
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from pathlib import Path


class MetricsError(RuntimeError):
    """TensorBoard logging was asked for and cannot be done (the package is missing)."""


class Metrics:
    def __init__(self, writer=None, logdir: Path | None = None):
        self.writer, self.logdir = writer, logdir
        self.series: dict[str, list[tuple[int, float]]] = defaultdict(list)

    @classmethod
    def open(cls, logdir: str | os.PathLike) -> Metrics:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as exc:      # torch's module needs the tensorboard package
            raise MetricsError(f"TensorBoard logging needs the tensorboard package (requirements.txt): {exc}; "
                               "or turn it off (--no-tensorboard)") from None
        logdir = Path(logdir)
        logdir.mkdir(parents=True, exist_ok=True)
        return cls(SummaryWriter(log_dir=str(logdir), flush_secs=10), logdir)

    @classmethod
    def off(cls) -> Metrics:
        return cls()

    @property
    def enabled(self) -> bool:
        return self.writer is not None

    def scalar(self, tag: str, value: float, step: int) -> None:
        value = float(value)
        if not math.isfinite(value):      # TensorBoard would plot it as a gap anyway; keep the files clean
            return
        self.series[tag].append((int(step), value))
        if self.writer is not None:
            self.writer.add_scalar(tag, value, int(step))

    def flush(self) -> None:
        if self.writer is not None:
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def plot_losses(self, path: str | os.PathLike) -> Path | None:
        """One panel per phase (`task_NN/<phase>/loss` grouped by phase), a line per task; None if no losses."""
        losses = {t: s for t, s in self.series.items() if t.endswith("/loss") and t.startswith("task_")}
        if not losses:
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        phases: dict[str, dict[str, list[tuple[int, float]]]] = defaultdict(dict)
        for tag, series in sorted(losses.items()):
            task, phase = tag.split("/")[0], "/".join(tag.split("/")[1:-1])
            phases[phase][task] = series
        fig, axes = plt.subplots(1, len(phases), figsize=(4.2 * len(phases), 3.2), squeeze=False)
        for ax, (phase, tasks) in zip(axes[0], sorted(phases.items()), strict=True):
            for task, series in tasks.items():
                steps, values = zip(*series, strict=True)
                ax.plot(steps, values, lw=1, label=task)
            ax.set_title(phase, fontsize=9)
            ax.set_xlabel("optimiser step")
            ax.set_ylabel("loss (mean over the logging window)")
            ax.legend(fontsize=7)
        fig.tight_layout()
        path = Path(path)
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path
