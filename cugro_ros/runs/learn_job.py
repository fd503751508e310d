"""Learning one task at a time into a run directory: the learner node's worker process (ROS-free),
both halves of its protocol (`Worker` is the parent's side).

    python -m cugro_ros.runs.learn_job      # JSON lines in on stdin, JSON lines out on stdout

The learner node keeps its executor free by running `learn_next_task` in this separate process
(a Python thread doing torch work would compete with the executor for the GIL on two cores). The
protocol is one JSON object per line:

    in:   {"cmd": "learn", "job": ID, "request": {LearnRequest fields}}
          {"cmd": "cancel", "job": ID}
    out:  {"event": "ready", "pid": PID}
          {"event": "progress", "job": ID, "phase", "what", "step", "total", "loss", "rate", "eta_s", ...}
          {"event": "log", "job": ID, "text": "..."}                 (the learner's phase lines)
          {"event": "done", "job": ID, "result": {...}}              (learned, or already known)
          {"event": "cancelled", "job": ID} | {"event": "error", "job": ID, "message": "..."}

`learn_next_task` is `ContinualTrainer.run` for a single new task: it loads the run directory's
last complete checkpoint `task_NN/` (checking method and config), does nothing if the dataset's
task spec was learned already, resumes a phase checkpoint `task_NN.partial/` of the same dataset,
and writes `task_NN/` atomically. Progress and cancellation go through `ProgressSink`, a
`ProgressLog` whose bars report (phase, step, loss, rate, ETA) and raise `Cancelled` when asked
to stop, so the learner core needs no hook of its own. A cancelled task keeps its last phase
checkpoint: asking again for the same dataset resumes it.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cugro_ros.core.cugro.loops import steps_for
from cugro_ros.core.metrics import Metrics
from cugro_ros.core.progress import ProgressLog

Emit = Callable[[dict[str, Any]], None]

# Which phase a progress bar belongs to, from the description the learner gives it.
_BAR_PHASES = (("pseudo samples", "replay"), ("state model", "state"), ("behavior model", "behavior"),
               ("critic", "critic"))
PROGRESS_MIN_PERIOD_S = 0.25   # at most 4 progress events per second


class LearnJobError(ValueError):
    """The request cannot be learned (bad config, incompatible run directory, bad dataset)."""


class Cancelled(Exception):
    """The job was cancelled; the last phase checkpoint is kept."""


@dataclass
class LearnRequest:
    run_dir: str                       # task_NN/ checkpoints go here
    paths: list[str]                   # the new task's dataset file(s), one task, in order
    method: str = "cugro"
    config: str = "cpu"                # learner profile name or YAML path
    overrides: dict[str, Any] = field(default_factory=dict)   # dotted keys, e.g. {"critic.steps": 500}
    old_paths: list[list[str]] = field(default_factory=list)  # files of tasks 0..K-1 (methods replaying real data)
    final: bool = False                # the sequence's known last task
    tensorboard: bool = True           # every phase's loss under RUN_DIR/tensorboard/ (core/metrics.py)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LearnRequest:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise LearnJobError(f"learn request has unknown field(s) {sorted(unknown)}")
        return cls(**data)


def load_learning_config(config: str, overrides: dict[str, Any] | None = None):
    """The learner config of a profile/YAML with dotted overrides; raises LearnJobError."""
    from cugro_ros.core.cugro.config import ConfigError, load_config

    try:
        return load_config(config, overrides or None)
    except ConfigError as exc:
        raise LearnJobError(str(exc)) from None


# --------------------------------------------------------------------------------------------
# Progress


class _Bar:
    """What `fit` and the replay generation drive: `with bar:`, `update(n)`, `set_postfix(loss=...)`."""

    def __init__(self, sink: ProgressSink, total: int, desc: str):
        self.sink, self.total, self.desc, self.n = sink, int(total), desc, 0
        self.loss: float | None = None
        self.started = time.perf_counter()

    def __enter__(self) -> _Bar:
        self.sink._begin(self)
        return self

    def __exit__(self, *exc) -> bool:
        self.sink._end(self)
        return False

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        self.sink._tick(self)

    def set_postfix(self, refresh: bool = True, **values: Any) -> None:
        try:
            self.loss = float(values.get("loss", self.loss))
        except (TypeError, ValueError):
            pass


class ProgressSink(ProgressLog):
    """A `ProgressLog` that turns the learner's bars and phase lines into progress events.

    `plan` maps phase -> planned units (gradient steps; pseudo samples for `replay`), so that the
    ETA of the whole task can be estimated from the rates measured so far.
    """

    def __init__(self, emit: Emit, cancelled: Callable[[], bool] = lambda: False):
        super().__init__(enabled=False)
        self.emit, self.cancelled = emit, cancelled
        self.plan: dict[str, int] = {}
        self.phases_done: list[str] = []
        self.rates: dict[str, float] = {}   # "fit" (steps/s), "samples" (pseudo samples/s)
        self.current: _Bar | None = None
        self.started = time.perf_counter()
        self._last_emit = 0.0

    # ProgressLog interface --------------------------------------------------------------------
    def bar(self, total: int, desc: str) -> _Bar:
        return _Bar(self, total, desc)

    def info(self, message: str) -> None:
        self.emit({"event": "log", "text": message})

    # Called by learn_next_task -----------------------------------------------------------------
    def phase_done(self, phases_done: list[str]) -> None:
        self.phases_done = list(phases_done)
        self._emit_progress(force=True)

    def check_cancel(self) -> None:
        if self.cancelled():
            raise Cancelled()

    # Bars --------------------------------------------------------------------------------------
    def _begin(self, bar: _Bar) -> None:
        self.check_cancel()
        self.current = bar
        self._emit_progress(force=True)

    def _end(self, bar: _Bar) -> None:
        seconds = time.perf_counter() - bar.started
        if bar.n and seconds > 0:
            self.rates["samples" if self._phase_of(bar) == "replay" else "fit"] = bar.n / seconds
        self.current = None

    def _tick(self, bar: _Bar) -> None:
        self._emit_progress()
        self.check_cancel()

    @staticmethod
    def _phase_of(bar: _Bar) -> str:
        return next((phase for key, phase in _BAR_PHASES if key in bar.desc), "other")

    def current_phase(self) -> str:
        from cugro_ros.core.cugro.learner import PHASES

        if self.current is not None:
            return self._phase_of(self.current)
        return next((p for p in PHASES if p not in self.phases_done), "saving")

    def eta(self) -> tuple[float | None, float | None]:
        """(seconds left in the current bar, seconds left in the task), None where no rate is known yet."""
        bar = self.current
        phase_eta = None
        if bar is not None and bar.n > 0:
            rate = bar.n / max(time.perf_counter() - bar.started, 1e-9)
            phase_eta = max(bar.total - bar.n, 0) / rate
        fit_rate, sample_rate = self.rates.get("fit"), self.rates.get("samples")
        if bar is not None and bar.n > 0:
            rate = bar.n / max(time.perf_counter() - bar.started, 1e-9)
            if self._phase_of(bar) == "replay":
                sample_rate = sample_rate or rate
            else:
                fit_rate = rate
        now = self.current_phase()
        left = phase_eta or 0.0
        for phase, units in self.plan.items():
            if phase in self.phases_done or phase == now or units <= 0:
                continue
            rate = sample_rate if phase in ("replay", "relabel") else fit_rate
            if rate is None:
                return phase_eta, None
            left += units / rate
        return phase_eta, (left if (phase_eta is not None or now not in self.plan) else None)

    def snapshot(self) -> dict[str, Any]:
        bar = self.current
        phase_eta, eta = self.eta()
        return {"phase": self.current_phase(), "what": bar.desc if bar else "", "step": bar.n if bar else 0,
                "total": bar.total if bar else 0, "loss": bar.loss if bar else None,
                "rate": round(bar.n / max(time.perf_counter() - bar.started, 1e-9), 2) if bar and bar.n else None,
                "phase_eta_s": None if phase_eta is None else round(phase_eta, 1),
                "eta_s": None if eta is None else round(eta, 1), "phases_done": list(self.phases_done),
                "elapsed_s": round(time.perf_counter() - self.started, 1)}

    def _emit_progress(self, force: bool = False) -> None:
        now = time.perf_counter()
        if force or now - self._last_emit >= PROGRESS_MIN_PERIOD_S:
            self._last_emit = now
            self.emit({"event": "progress", **self.snapshot()})


def plan_units(config, method, real_rows: int, replay_rows: int, position: int, final: bool) -> dict[str, int]:
    """Planned work per phase of task `position` (gradient steps; pseudo samples for replay/relabel)."""
    generated = method.state_source in ("generated", "noise") and position > 0
    policy_rows = real_rows + replay_rows
    train_state = method.needs_state_model and (not final or config.state.train_on_final_task)
    state_rows = real_rows + (replay_rows if method.state_source == "generated" else 0)
    c = config
    return {
        "replay": replay_rows if generated else 0,
        "state": steps_for(c.state.steps, c.state.epochs, state_rows, c.state.batch_size) if train_state else 0,
        "behavior": steps_for(c.behavior.steps, c.behavior.epochs, policy_rows, c.behavior.batch_size),
        "relabel": replay_rows if generated and method.labels_from_old_critic and c.replay.regenerate_actions else 0,
        "critic": steps_for(c.critic.steps, c.critic.epochs, real_rows, c.critic.batch_size)
        * c.critic.value_iterations,
    }


# --------------------------------------------------------------------------------------------
# One task


def learn_next_task(req: LearnRequest, sink: ProgressSink) -> dict[str, Any]:
    """Learn the task of `req.paths` as the next task of `req.run_dir` (see the module docstring)."""
    from cugro_ros.core.cugro.checkpoint import CheckpointError, write_checkpoint
    from cugro_ros.core.cugro.learner import CuGROLearner, LearnerError, dataset_fingerprint
    from cugro_ros.core.cugro.methods import get_method
    from cugro_ros.core.data import DatasetError, read_dataset
    from cugro_ros.runs.run_dir import checkpoint_name, completed_checkpoints, incompatibility, partial_checkpoint

    start = time.perf_counter()
    config = load_learning_config(req.config, req.overrides)
    try:
        method = get_method(req.method)
    except ValueError as exc:
        raise LearnJobError(str(exc)) from None
    if method.joint:
        raise LearnJobError("method 'multitask' learns every task in one stage: use `cugro train`, not the node")
    config = method.configure(config)
    try:
        dataset = read_dataset(req.paths)
    except DatasetError as exc:
        raise LearnJobError(str(exc)) from None
    fingerprint = dataset_fingerprint(dataset)
    run_dir = Path(req.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)

    def compatible(learner: CuGROLearner, where: Path) -> None:
        problem = incompatibility(where, learner.method.name, learner.config.to_dict(), method.name,
                                  config.to_dict())
        if problem:
            raise LearnJobError(problem)

    learner, progress = None, None
    done = completed_checkpoints(run_dir)
    try:
        if done:
            last = max(done)
            if sorted(done) != list(range(last + 1)):
                raise LearnJobError(f"{run_dir}: complete checkpoints {sorted(done)} are not 0..{last}")
            learner, _ = CuGROLearner.from_checkpoint(done[last], sink)
            compatible(learner, done[last])
            for k, record in enumerate(learner.records):
                if record.spec == dataset.spec:
                    return {"status": "known", "position": k, "checkpoint": str(done.get(k, done[last])),
                            "spec": dataset.spec.to_dict(), "same_dataset": record.fingerprint == fingerprint,
                            "num_tasks": learner.num_tasks}
        position = learner.num_tasks if learner is not None else 0
        partial = partial_checkpoint(run_dir, position)
        if partial.is_dir():
            try:
                resumed, progress = CuGROLearner.from_checkpoint(partial, sink)
                compatible(resumed, partial)
                same = (progress is not None and progress.position == position
                        and (len(resumed.records) <= position or resumed.records[position].fingerprint == fingerprint))
            except (CheckpointError, LearnJobError) as exc:
                sink.info(f"phase checkpoint {partial} is unusable ({exc}): discarded")
                same = False
            if same:
                learner = resumed
                sink.info(f"resuming task {position} after phase(s) {', '.join(progress.phases_done)} from {partial}")
            else:
                progress = None
                shutil.rmtree(partial, ignore_errors=True)
        if learner is None:
            learner = CuGROLearner(config, method, sink)
        learner.config, learner.log = config, sink
        old = None
        if method.needs_old_datasets and position > 0:
            if len(req.old_paths) < position:
                raise LearnJobError(f"method '{method.name}' replays real data: the files of the {position} "
                                    f"earlier task(s) are needed, {len(req.old_paths)} given")
            old = [read_dataset(p) for p in req.old_paths[:position]]
        replay_rows = (sum(len(d) for d in old) if old else
                       max(1, round(config.replay.pseudo_ratio * len(dataset))) * position if method.replays else 0)
        sink.plan = plan_units(config, method, len(dataset), replay_rows, position, req.final)
        sink.phase_done(progress.phases_done if progress else [])
        resumed_phases = list(progress.phases_done) if progress else []

        def on_phase(lrn: CuGROLearner, prog) -> None:
            if not prog.complete:
                write_checkpoint(partial, lrn.manifest(prog), lrn.weights(), lrn.replay_arrays(prog))
            sink.phase_done(prog.phases_done)
            if not prog.complete:
                sink.check_cancel()

        sink.check_cancel()
        sink.metrics = Metrics.open(run_dir / "tensorboard") if req.tensorboard else None
        try:
            progress = learner.learn_task(dataset, old_datasets=old, final=req.final, progress=progress,
                                          on_phase=on_phase)
        finally:
            if sink.metrics is not None:
                sink.metrics.close()
        path = write_checkpoint(run_dir / checkpoint_name(position), learner.manifest(progress), learner.weights())
        shutil.rmtree(partial, ignore_errors=True)
    except (CheckpointError, LearnerError, DatasetError) as exc:
        raise LearnJobError(str(exc)) from None
    return {"status": "learned", "position": position, "checkpoint": str(path), "spec": dataset.spec.to_dict(),
            "transitions": len(dataset), "fingerprint": fingerprint, "num_tasks": learner.num_tasks,
            "resumed_phases": resumed_phases, "seconds": round(time.perf_counter() - start, 3),
            "phases": {name: stats.get("seconds") for name, stats in progress.phases.items()}}


# --------------------------------------------------------------------------------------------
# The parent's side: the worker process as the learner node sees it


class Worker:
    """Starts `python -m cugro_ros.runs.learn_job` (below): JSON lines in and out, events on a queue."""

    def __init__(self, log):
        env = dict(os.environ, CUGRO_WORKER_PARENT=str(os.getpid()), PYTHONUNBUFFERED="1")
        env.setdefault("OMP_NUM_THREADS", "1")   # the config's torch_threads sets torch's own pool
        # A process group of its own: the terminal's Ctrl-C (to the node's whole group, under `ros2 run` and
        # `ros2 launch`) is the node's to act on. Arriving while the worker still imports torch, it raised
        # KeyboardInterrupt there, a traceback on a clean stop; the node stops the worker itself (stop()).
        self.proc = subprocess.Popen([sys.executable, "-m", "cugro_ros.runs.learn_job"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, bufsize=1, env=env, process_group=0)
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.ready = False
        self.pid = self.proc.pid
        self._log = log
        threading.Thread(target=self._read, name="learner-worker-events", daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            try:
                self.events.put(json.loads(line))
            except json.JSONDecodeError:
                self._log(f"worker wrote a line that is not JSON: {line[:120]!r}")
        self.events.put({"event": "exit"})

    def send(self, message: dict[str, Any]) -> bool:
        try:
            self.proc.stdin.write(json.dumps(message) + "\n")
            self.proc.stdin.flush()
            return True
        except (BrokenPipeError, OSError, ValueError):
            return False

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 2.5) -> None:
        """Close the pipe and wait: the job stops at its next step (a phase checkpoint already written is
        kept), the worker exits; killed after `timeout_s`, inside the node's stop deadline."""
        if not self.ready and self.alive:
            self.proc.terminate()     # still importing torch: nothing to lose
        try:
            self.proc.stdin.close()   # EOF: the worker stops its job at the next progress point and exits
        except OSError:
            pass
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


# --------------------------------------------------------------------------------------------
# The worker process itself


def _die_with_parent() -> bool:
    """Linux: get SIGTERM when the node that started us dies (even by SIGKILL); False if it is gone already."""
    parent = os.environ.get("CUGRO_WORKER_PARENT")
    if not parent:
        return True
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    return os.getppid() == int(parent)


def main() -> int:
    """Serve learn jobs from stdin until EOF (the node closed the pipe or died)."""
    # The node stops us by closing stdin (or cancelling the job). It starts us in a process group of our
    # own, out of the terminal's Ctrl-C; one sent to us by hand is the node's to act on too.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if not _die_with_parent():
        return 0
    protocol = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)            # anything printed by libraries goes to stderr, never into the protocol
    lock = threading.Lock()
    cancelled: set[Any] = set()
    jobs: queue.Queue[dict[str, Any] | None] = queue.Queue()
    orphaned = threading.Event()

    def emit(event: dict[str, Any]) -> None:
        with lock:
            protocol.write(json.dumps(event) + "\n")

    def reader() -> None:
        for line in sys.stdin:
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                emit({"event": "error", "job": None, "message": f"worker: not a JSON line: {line[:80]!r}"})
                continue
            if msg.get("cmd") == "cancel":
                cancelled.add(msg.get("job"))
            elif msg.get("cmd") == "learn":
                jobs.put(msg)
        orphaned.set()        # stdin closed: stop the running job at its next progress point and exit
        jobs.put(None)

    import torch  # noqa: F401  (import the heavy parts before announcing readiness)

    import cugro_ros.core.cugro.learner  # noqa: F401

    threading.Thread(target=reader, name="worker-stdin", daemon=True).start()
    emit({"event": "ready", "pid": os.getpid()})
    while True:
        msg = jobs.get()
        if msg is None:
            gc.freeze()   # skip the final collection of torch's module objects: 0.45 s of the node's stop
            return 0
        job = msg.get("job")

        def job_emit(event: dict[str, Any], job=job) -> None:
            emit({**event, "job": job})

        sink = ProgressSink(job_emit, lambda job=job: job in cancelled or orphaned.is_set())
        try:
            result = learn_next_task(LearnRequest.from_dict(msg.get("request", {})), sink)
            job_emit({"event": "done", "result": result})
        except Cancelled:
            job_emit({"event": "cancelled"})
        except LearnJobError as exc:
            job_emit({"event": "error", "message": str(exc)})
        except Exception as exc:  # reported, and the worker serves the next job
            import traceback

            traceback.print_exc()
            job_emit({"event": "error", "message": f"{type(exc).__name__}: {exc}"})
        cancelled.discard(job)


if __name__ == "__main__":
    sys.exit(main())
