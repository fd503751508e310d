"""`Recording`: the recorder's file logic, ROS-free: which task file each message goes to.

It is fed, in arrival order, the serialized task and transition messages and returns-of-task
notes, and keeps one `DatasetWriter` per task:

- a task message whose spec differs from the current one opens a new file (the first message
  of that file is the task message as received) and finishes the previous one;
- transitions that arrive before any task message wait (up to `max_pending`, then the oldest
  are dropped and counted);
- per-topic delivery is in order, but across topics it is not: under load the new task's
  message can overtake the last transitions of the old task. The simulator starts `seq` at 0
  with every task, so after a switch the old file keeps taking the transitions that continue its
  sequence (seq == last + 1) until the first one that does not, or `drain_timeout_s`;
- a task with no transition leaves no file;
- `on_returns(..., finish=True, transitions=N)` (the collector's end-of-task report) finishes the
  task's file once it holds the N transitions the report counts (or after `drain_timeout_s`): the
  last task of a sequence is finished and announced without stopping the recorder;
- `tick()` closes the open chunk when it is older than `flush_period_s`, so a killed recorder
  loses at most `chunk_transitions` transitions or `flush_period_s` of stream, whichever is less.

Finished files are reported through `on_finished(info)` (path, task spec, counts, returns).

`ThreadedRecording` feeds a `Recording` from a writer thread of its own: the recorder node's callbacks
only queue what arrived, so file I/O never blocks the subscriptions; it also counts what /diagnostics
reports.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cugro_ros.core.data.cdr import CdrError, decode_string
from cugro_ros.core.data.dataset_format import DEFAULT_CHUNK_TRANSITIONS, DatasetWriter, dataset_file_name
from cugro_ros.core.tasks import TaskSpec, TaskSpecError


@dataclass
class RecordingConfig:
    output_dir: str = "datasets"
    file_pattern: str = "task{index:03d}_{family}_{stamp}.mcap"
    compression: str = "zstd"
    chunk_transitions: int = DEFAULT_CHUNK_TRANSITIONS
    flush_period_s: float = 1.0
    drain_timeout_s: float = 2.0
    max_pending: int = 100_000
    task_topic: str = "/task"
    transition_topic: str = "/transition"
    channel_metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # extra keys per topic


@dataclass
class RecordingStats:
    received: int = 0            # transitions handed in
    written: int = 0             # transitions written to a file
    rejected: int = 0            # malformed transitions (wrong size/layout)
    rejected_tasks: int = 0      # task messages that did not parse as a TaskSpec
    dropped_no_task: int = 0     # transitions dropped because no task message came in time
    dropped_write_error: int = 0  # transitions lost because a file could not be written
    seq_gaps: int = 0            # transitions missing according to the seq field (finished files)
    files_finished: int = 0
    last_error: str = ""
    finished: list[dict[str, Any]] = field(default_factory=list)


def _seq_of(payloads: list[bytes], writer: DatasetWriter) -> np.ndarray | None:
    """The `seq` field of serialized transitions of the writer's layout (None for other sizes)."""
    cdr = writer.cdr
    if cdr is None:
        return None
    at = cdr.header_size + 8 * cdr.layout.offsets["seq"]
    return np.array([np.frombuffer(p, "<f8", 1, at)[0] if len(p) == cdr.size else -1.0 for p in payloads])


class Recording:
    """Routes messages to per-task dataset files (single-threaded: call from one thread)."""

    def __init__(self, config: RecordingConfig, *, on_finished: Callable[[dict[str, Any]], None] | None = None,
                 endpoint_info: Callable[[str], tuple[list[dict[str, Any]], str | None]] | None = None,
                 log: Callable[[str], None] | None = None):
        self.config = config
        self.on_finished = on_finished or (lambda info: None)
        self.endpoint_info = endpoint_info or (lambda topic: ([], None))
        self.log = log or (lambda text: None)
        self.stats = RecordingStats()
        self.current: DatasetWriter | None = None
        self.draining: DatasetWriter | None = None
        self._drain_deadline = 0.0
        self._drain_expect: int | None = None   # transitions the draining file should end with, if known
        self._last_flush = time.monotonic()
        self._pending: deque[tuple[bytes, int]] = deque()
        self._closed = False

    # ---- input --------------------------------------------------------------------------------

    def on_task(self, data: bytes, log_time: int) -> None:
        try:
            spec = TaskSpec.from_json(decode_string(data))
        except (CdrError, TaskSpecError) as exc:
            self.stats.rejected_tasks += 1
            self.stats.last_error = f"task message rejected: {exc}"
            self.log(self.stats.last_error)
            return
        if self.current is not None and self.current.spec == spec:
            self._guard(self.current, lambda w: w.write_task(data, log_time))  # a reset: same task, same file
            return
        self._start_drain()
        self.current = self._open(spec)
        if self.current is not None:
            self._guard(self.current, lambda w: w.write_task(data, log_time))
            pending, self._pending = list(self._pending), deque()
            if pending:
                self.on_transitions([p for p, _ in pending], [t for _, t in pending], counted=True)

    def on_transitions(self, payloads: list[bytes], log_times: list[int], *, counted: bool = False) -> None:
        if not counted:
            self.stats.received += len(payloads)
        if self.draining is not None and payloads:
            seq = _seq_of(payloads, self.draining)
            last = self.draining.last_seq
            expected = last + 1 + np.arange(len(payloads)) if last is not None else None
            k = 0
            if seq is not None and expected is not None:
                cont = seq == expected
                k = len(payloads) if cont.all() else int(np.argmin(cont))
            if k:
                self._write(self.draining, payloads[:k], log_times[:k])
                payloads, log_times = payloads[k:], log_times[k:]
            if payloads or self._drain_complete():
                # The new task's stream has begun, or the file holds what its report counts: nothing
                # of it can follow.
                self._finish_draining()
        if not payloads:
            return
        if self.current is None:
            self._pending.extend(zip(payloads, log_times, strict=True))
            while len(self._pending) > self.config.max_pending:
                self._pending.popleft()
                self.stats.dropped_no_task += 1
            return
        self._write(self.current, payloads, log_times)

    def on_returns(self, spec: TaskSpec, behavior_return: float | None, random_return: float | None, *,
                   finish: bool = False, transitions: int | None = None) -> bool:
        """Returns of a task's behavior agent / random policy; applied to that task's open file.
        `finish`: the report ends the task (`transitions` of it were sent): its file is finished once it
        holds them, or after drain_timeout_s. Returns False (and logs) when the file is already finished."""
        for writer in (self.current, self.draining):
            if writer is not None and writer.spec == spec:
                writer.set_returns(behavior_return, random_return)
                if finish and writer is self.current:
                    self._start_drain(expect=transitions)
                    if self._drain_complete():
                        self._finish_draining()
                return True
        self.stats.last_error = (f"returns for {spec.describe()} arrived when its file was no longer open; "
                                 "publish them before switching task")
        self.log(self.stats.last_error)
        return False

    def tick(self, now: float | None = None) -> None:
        """Periodic work: end a drain that timed out; close a chunk older than flush_period_s."""
        now = time.monotonic() if now is None else now
        if self.draining is not None and now >= self._drain_deadline:
            self._finish_draining()
        if now - self._last_flush >= self.config.flush_period_s:
            self._last_flush = now
            if self.current is not None:
                self._guard(self.current, lambda w: w.flush())

    def close(self) -> None:
        """Finish every open file (shutdown)."""
        if self._closed:
            return
        self._closed = True
        self._finish_draining()
        if self.current is not None:
            self._finish(self.current)
            self.current = None
        if self._pending:
            self.stats.dropped_no_task += len(self._pending)
            self.log(f"{len(self._pending)} transitions arrived without any task message and were not recorded")
            self._pending.clear()

    # ---- files ------------------------------------------------------------------------------

    def _path_for(self, spec: TaskSpec) -> Path:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        name = dataset_file_name(spec, self.config.file_pattern, stamp=stamp)
        path = Path(self.config.output_dir) / name
        k = 1
        while path.exists():
            path = Path(self.config.output_dir) / f"{name[:-5]}_{k}.mcap"
            k += 1
        return path

    def _open(self, spec: TaskSpec) -> DatasetWriter | None:
        c = self.config
        task_qos, task_hash = self.endpoint_info(c.task_topic)
        tr_qos, tr_hash = self.endpoint_info(c.transition_topic)
        hashes = {}
        if task_hash:
            hashes["std_msgs/msg/String"] = task_hash
        if tr_hash:
            hashes["std_msgs/msg/Float64MultiArray"] = tr_hash
        try:
            os.makedirs(c.output_dir, exist_ok=True)
            path = self._path_for(spec)
            writer = DatasetWriter(path, spec, task_topic=c.task_topic, transition_topic=c.transition_topic,
                                   compression=c.compression, chunk_transitions=c.chunk_transitions,
                                   task_qos=task_qos or None, transition_qos=tr_qos or None, type_hashes=hashes,
                                   channel_metadata=c.channel_metadata, source="recorder")
        except (OSError, ValueError) as exc:
            self.stats.last_error = f"cannot open a dataset file for {spec.describe()}: {exc}"
            self.log(self.stats.last_error)
            return None
        self.log(f"recording {spec.describe()} to {path}")
        return writer

    def _write(self, writer: DatasetWriter, payloads: list[bytes], log_times: list[int]) -> None:
        before = writer.count

        def write(w: DatasetWriter) -> None:
            rejected = w.write_raw(payloads, log_times)
            if rejected:
                self.stats.rejected += rejected
                self.stats.last_error = f"transition rejected: {w.last_error}"
                self.log(self.stats.last_error)

        if not self._guard(writer, write):
            self.stats.dropped_write_error += len(payloads) - (writer.count - before)
        self.stats.written += writer.count - before

    def _guard(self, writer: DatasetWriter, fn) -> bool:
        """Run a write; on an OS error keep the node alive, count it, and stop using the file."""
        try:
            fn(writer)
            return True
        except OSError as exc:
            self.stats.last_error = f"writing {writer.path} failed: {exc}"
            self.log(self.stats.last_error)
            writer.abandon()
            if writer is self.current:
                self.current = None
            if writer is self.draining:
                self.draining = None
            return False

    def _start_drain(self, expect: int | None = None) -> None:
        self._finish_draining()
        self._drain_expect = expect
        if self.current is None:
            return
        if self.current.count == 0:
            self._discard(self.current)
        else:
            self.draining = self.current
            self._drain_deadline = time.monotonic() + self.config.drain_timeout_s
        self.current = None

    def _drain_complete(self) -> bool:
        """The draining file holds the transitions its task's report counts."""
        return (self.draining is not None and self._drain_expect is not None
                and self.draining.count >= self._drain_expect)

    def _finish_draining(self) -> None:
        if self.draining is not None:
            self._finish(self.draining)
            self.draining = None

    def _discard(self, writer: DatasetWriter) -> None:
        writer.abandon()
        try:
            writer.path.unlink()
        except OSError:
            pass
        self.log(f"{writer.spec.describe()} had no transitions: no file kept")

    def _finish(self, writer: DatasetWriter) -> None:
        if writer.count == 0:
            self._discard(writer)
            return
        try:
            info = writer.finish()
        except OSError as exc:
            self.stats.last_error = f"finishing {writer.path} failed: {exc}"
            self.log(self.stats.last_error)
            writer.abandon()
            return
        info["task_spec"] = writer.spec.to_dict()
        self.stats.files_finished += 1
        self.stats.seq_gaps += int(info["seq_gaps"])
        self.stats.finished.append(info)
        self.log(f"finished {writer.path}: {info['transitions']} transitions, {info['seq_gaps']} missing by seq")
        self.on_finished(info)


_TASK, _TRANSITION, _RETURNS = 0, 1, 2   # what a queued item is
WRITER_BATCH = 500        # the writer thread wakes for this many queued messages...
WRITER_PERIOD_S = 0.02    # ...or after this long
WRITER_MAX_BATCH = 20000  # and takes at most this many per step


class ThreadedRecording:
    """A `Recording` worked by a writer thread: `put_*` (from one other thread, the node's callbacks) only
    queue; the thread takes the queue in batches and calls the recording. An unexpected error in a step is
    counted in the stats and logged through `log_error`, and the thread goes on."""

    def __init__(self, recording: Recording, log_error: Callable[[str], None]):
        self.recording = recording
        self.received = 0        # transitions queued
        self._log_error = log_error
        self._queue: deque[tuple[int, Any, int]] = deque()
        self._stop = threading.Event()
        self._last_report = (time.monotonic(), 0, 0)
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()

    def put_task(self, data: bytes, log_time: int) -> None:
        self._queue.append((_TASK, data, log_time))

    def put_transition(self, data: bytes, log_time: int) -> None:
        self._queue.append((_TRANSITION, data, log_time))
        self.received += 1

    def put_returns(self, spec: TaskSpec, behavior_return: float | None, random_return: float | None, *,
                    finish: bool, transitions: int | None, log_time: int) -> None:
        """`Recording.on_returns`, in arrival order with the messages."""
        self._queue.append((_RETURNS, (spec, behavior_return, random_return, finish, transitions), log_time))

    def close(self, timeout_s: float) -> bool:
        """Write out the backlog and finish every open file; False when that took longer than `timeout_s`."""
        self._stop.set()
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        q, rec = self._queue, self.recording
        last = time.monotonic()
        while True:
            # Work in batches of at least WRITER_BATCH messages (or every WRITER_PERIOD_S): per-call
            # costs are paid once per batch, and the other threads get the GIL in between.
            if len(q) < WRITER_BATCH and time.monotonic() - last < WRITER_PERIOD_S and not self._stop.is_set():
                time.sleep(0.002)
                continue
            last = time.monotonic()
            if not q:
                if self._stop.is_set():
                    break
                self._step(rec.tick)
                continue
            payloads: list[bytes] = []
            times: list[int] = []
            for _ in range(min(len(q), WRITER_MAX_BATCH)):
                kind, data, log_time = q.popleft()
                if kind == _TRANSITION:
                    payloads.append(data)
                    times.append(log_time)
                    continue
                if payloads:
                    self._step(rec.on_transitions, payloads, times, lost_on_error=len(payloads))
                    payloads, times = [], []
                if kind == _TASK:
                    self._step(rec.on_task, data, log_time)
                else:
                    spec, behavior, random, finish, count = data
                    self._step(rec.on_returns, spec, behavior, random, finish=finish, transitions=count)
            if payloads:
                self._step(rec.on_transitions, payloads, times, lost_on_error=len(payloads))
            self._step(rec.tick)
        self._step(rec.close)

    def _step(self, fn: Callable[..., Any], *args: Any, lost_on_error: int = 0, **kwargs: Any) -> None:
        try:
            fn(*args, **kwargs)
        except Exception as exc:  # a bug or an unforeseen I/O failure must not silently stop recording
            s = self.recording.stats
            s.last_error = f"{type(exc).__name__}: {exc}"
            s.dropped_write_error += lost_on_error
            self._log_error(f"recorder writer: {s.last_error}")

    # ---- diagnostics ------------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        """The counts /diagnostics reports (docs/datasets.md)."""
        rec = self.recording
        s, current = rec.stats, rec.current
        live_gaps = sum(w.seq_gaps for w in (current, rec.draining) if w is not None)
        return {"received": self.received, "written": s.written, "backlog": len(self._queue),
                "rejected": s.rejected, "rejected_tasks": s.rejected_tasks, "dropped_no_task": s.dropped_no_task,
                "dropped_write_error": s.dropped_write_error, "missing_by_seq": s.seq_gaps + live_gaps,
                "files_finished": s.files_finished, "current_file": str(current.path) if current else "",
                "current_transitions": current.count if current else 0, "last_error": s.last_error}

    def report(self, now: float) -> tuple[str, int, dict[str, Any]]:
        """(message, level, values) of a /diagnostics status; the rates since the previous report."""
        values = self.stats()
        t0, received0, written0 = self._last_report
        dt = max(now - t0, 1e-9)
        values["rate_in_hz"] = round((values["received"] - received0) / dt, 1)
        values["rate_written_hz"] = round((values["written"] - written0) / dt, 1)
        self._last_report = (now, values["received"], values["written"])
        if values["dropped_write_error"]:
            return "write errors: transitions lost", 2, values
        if values["rejected"] or values["dropped_no_task"] or values["missing_by_seq"] or values["rejected_tasks"]:
            return "some transitions were rejected, dropped or are missing", 1, values
        return ("recording" if values["current_file"] else "waiting for a task"), 0, values
