"""`ContinualTrainer`: a method over a task sequence, one checkpoint per task, resumable after a kill.

Run directory layout:

    OUT/task_00/            complete checkpoint after learning task 0 (see checkpoint.py)
    OUT/task_01/            ... after task 1
    OUT/task_02.partial/    phase checkpoint of the task in progress (replaced after every phase,
                            removed once task_02/ is written)

On start the trainer loads the last complete checkpoint, checks that it was made with the same
method, a compatible config and the same datasets, continues the partial task from its last
completed phase if there is one, and goes on with the remaining datasets. A kill during a phase
loses that phase's work only. `multitask` learns everything in one stage and writes one checkpoint,
named after the last task.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

from cugro_ros.core.cugro.checkpoint import CheckpointError, write_checkpoint
from cugro_ros.core.cugro.config import CuGROConfig
from cugro_ros.core.cugro.distributed import DistContext
from cugro_ros.core.cugro.learner import CuGROLearner, TaskProgress, dataset_fingerprint
from cugro_ros.core.cugro.methods import Method, get_method
from cugro_ros.core.data import Dataset
from cugro_ros.core.metrics import Metrics
from cugro_ros.core.progress import ProgressLog, is_main_process
from cugro_ros.runs.run_dir import (
    checkpoint_name,
    completed_checkpoints,
    config_differences,
    incompatibility,
    latest_checkpoint,
    partial_checkpoint,
)

__all__ = ["ContinualTrainer", "checkpoint_name", "completed_checkpoints", "config_differences", "latest_checkpoint"]

PhaseHook = Callable[[CuGROLearner, TaskProgress, Path], None]
TaskHook = Callable[[int, Path, CuGROLearner], None]


class ContinualTrainer:
    def __init__(self, config: CuGROConfig, method: Method | str, out_dir: str | Path,
                 log: ProgressLog | None = None, final: bool = True, tensorboard: bool = True):
        """`final`: the datasets given to `run` end the sequence (the state model may be skipped on the
        last one if `state.train_on_final_task` is false). `tensorboard`: every phase's loss and every
        evaluation row (the `on_task` hook's, through the same log) as TensorBoard scalars under
        OUT/tensorboard/, and OUT/losses.png at the end (core/metrics.py)."""
        self.method = get_method(method) if isinstance(method, str) else method
        self.config = self.method.configure(config)
        self.out_dir = Path(out_dir)
        self.log = log or ProgressLog()
        self.final = final
        self.tensorboard = tensorboard

    # -- resume checks --------------------------------------------------------------------------
    def _check_compatible(self, learner: CuGROLearner, path: Path, datasets: Sequence[Dataset]) -> None:
        problem = incompatibility(path, learner.method.name, learner.config.to_dict(), self.method.name,
                                  self.config.to_dict())
        if problem:
            raise CheckpointError(f"{problem}: use another --out directory")
        for k, record in enumerate(learner.records):
            if k < len(datasets) and dataset_fingerprint(datasets[k]) != record.fingerprint:
                raise CheckpointError(f"checkpoint {path} learned task {k} from another dataset than "
                                      f"{datasets[k].spec.describe()} (fingerprint differs)")
        if len(learner.records) > len(datasets):
            raise CheckpointError(f"checkpoint {path} already knows {len(learner.records)} tasks, "
                                  f"only {len(datasets)} dataset(s) given")

    def _load(self, path: Path, datasets: Sequence[Dataset]) -> tuple[CuGROLearner, TaskProgress | None]:
        learner, progress = CuGROLearner.from_checkpoint(path, self.log)   # with the stored config
        self._check_compatible(learner, path, datasets)
        learner.config = self.config   # only resume-free settings (logging, acting, evaluation) can differ
        return learner, progress

    # -- saving -----------------------------------------------------------------------------------
    def _save(self, learner: CuGROLearner, progress: TaskProgress, path: Path) -> Path:
        """Rank 0 writes; under torchrun every rank waits until the checkpoint is on disk."""
        if is_main_process():
            write_checkpoint(path, learner.manifest(progress), learner.weights(), learner.replay_arrays(progress))
        learner.dist.barrier()
        return path

    def _check_ranks_agree(self, datasets: Sequence[Dataset]) -> None:
        """Under torchrun: every rank loaded the same datasets and sees the same run directory."""
        ctx = DistContext.current()
        if not ctx.active:
            return
        ctx.check_same(" ".join(dataset_fingerprint(d) for d in datasets),
                       "the datasets (fingerprints) loaded")
        listing = sorted(p.name for p in self.out_dir.iterdir() if p.name.startswith("task_"))
        ctx.check_same(" ".join(listing), f"the checkpoints seen in {self.out_dir} (it must be one shared "
                       f"directory for all ranks)")

    def _partial_path(self, position: int) -> Path:
        return partial_checkpoint(self.out_dir, position)

    # -- the run ------------------------------------------------------------------------------------
    def run(self, datasets: Sequence[Dataset], on_task: TaskHook | None = None,
            on_phase: PhaseHook | None = None) -> list[Path]:
        """Learn `datasets` in order (skipping what the run directory already holds); the checkpoints."""
        if not datasets:
            raise ValueError("no datasets given")
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._check_ranks_agree(datasets)
        metrics = Metrics.open(self.out_dir / "tensorboard") if self.tensorboard and is_main_process() else None
        previous, self.log.metrics = self.log.metrics, metrics
        try:
            paths = self._run(datasets, on_task, on_phase)
        finally:     # on a failure only the (fast) close: a failing job must say why before torchrun stops it
            self.log.metrics = previous
            if metrics is not None:
                metrics.close()
        if metrics is not None:
            metrics.plot_losses(self.out_dir / "losses.png")
        return paths

    def _run(self, datasets: Sequence[Dataset], on_task: TaskHook | None, on_phase: PhaseHook | None) -> list[Path]:
        if self.method.joint:
            return [self._run_joint(datasets, on_task, on_phase)]
        done = completed_checkpoints(self.out_dir)
        learner: CuGROLearner | None = None
        start = 0
        if done:
            last = max(done)
            if sorted(done) != list(range(last + 1)):
                raise CheckpointError(f"{self.out_dir}: complete checkpoints {sorted(done)} are not 0..{last}")
            learner, _ = self._load(done[last], datasets)
            start = last + 1
            self.log.info(f"[{self.method.name}] resuming after task {last} from {done[last]}")
        paths = [done[k] for k in range(start)]
        for position in range(start, len(datasets)):
            progress = None
            partial = self._partial_path(position)
            if partial.is_dir():
                learner, progress = self._load(partial, datasets)
                if progress is None or progress.position != position:
                    raise CheckpointError(f"{partial} is not a phase checkpoint of task {position}")
                self.log.info(f"[{self.method.name}] resuming task {position} after phase(s) "
                              f"{', '.join(progress.phases_done)} from {partial}")
            if learner is None:
                learner = CuGROLearner(self.config, self.method, self.log)

            def phase_done(lrn: CuGROLearner, prog: TaskProgress, partial=partial) -> None:
                if not prog.complete:
                    self._save(lrn, prog, partial)
                if on_phase is not None:
                    on_phase(lrn, prog, partial)

            old = datasets[:position] if self.method.needs_old_datasets else None
            progress = learner.learn_task(datasets[position], old_datasets=old,
                                          final=self.final and position == len(datasets) - 1,
                                          progress=progress, on_phase=phase_done)
            path = self._save(learner, progress, self.out_dir / checkpoint_name(position))
            if is_main_process():
                shutil.rmtree(partial, ignore_errors=True)
            self.log.info(f"[{self.method.name}] task {position} done: checkpoint {path}")
            paths.append(path)
            if on_task is not None:
                on_task(position, path, learner)
        return paths

    def _run_joint(self, datasets: Sequence[Dataset], on_task: TaskHook | None, on_phase: PhaseHook | None) -> Path:
        position = len(datasets) - 1
        final_path = self.out_dir / checkpoint_name(position)
        if final_path.is_dir():
            learner, _ = self._load(final_path, datasets)
            self.log.info(f"[{self.method.name}] already trained: {final_path}")
            return final_path
        partial = self._partial_path(position)
        learner, progress = (self._load(partial, datasets) if partial.is_dir()
                             else (CuGROLearner(self.config, self.method, self.log), None))

        def phase_done(lrn: CuGROLearner, prog: TaskProgress) -> None:
            if not prog.complete:
                self._save(lrn, prog, partial)
            if on_phase is not None:
                on_phase(lrn, prog, partial)

        progress = learner.learn_joint(datasets, progress=progress, on_phase=phase_done)
        path = self._save(learner, progress, final_path)
        if is_main_process():
            shutil.rmtree(partial, ignore_errors=True)
        if on_task is not None:
            on_task(position, path, learner)
        return path
