"""The learner node's bookkeeping, ROS-free: `LearnerQueue` (what was learned from which files and what is
queued, kept in the run directory's ledger; the job being learned; refusals and counts) and `StreamDatasets`
(stream mode: the task and transition messages, as received, buffered per task into dataset files by the
recorder's own logic). ros/nodes/learner.py turns messages into these calls, runs the jobs in the worker
process of runs/learn_job.py and publishes the announcements they give.

`log` is the node's logger (info / warning / error).
"""

from __future__ import annotations

import json
import time
from collections import Counter, deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cugro_ros.core.tasks import TaskSpec
from cugro_ros.runs.learner_setup import LearnerParams
from cugro_ros.runs.paths import REASONS, PathRefused, dataset_spec, finished_dataset
from cugro_ros.runs.run_dir import LEDGER, load_ledger, save_ledger

IDLE, LEARNING, CANCELLING, STARTING = "idle", "learning", "cancelling", "starting worker"


def announced_paths(text: str) -> list[tuple[str, bool]]:
    """A `dataset` announcement's files, in order: every file finished so far, then the announced one (a
    restarted learner catches up), each with whether a duplicate of it is to be quiet (all but the announced
    one). ValueError for a malformed announcement."""
    payload = json.loads(text)
    if not isinstance(payload, dict) or not isinstance(payload.get("path"), str):
        raise ValueError("an announcement is a JSON object with a string 'path'")
    listed = payload.get("datasets", [])
    if not isinstance(listed, list):
        raise ValueError("'datasets' must be a list of paths")
    return [(p, True) for p in listed if isinstance(p, str) and p != payload["path"]] + [(payload["path"], False)]


def requested_paths(text: str) -> list[str]:
    """A `~/learn` request's files: `{"paths": [FILE, ...]}` (one task's files) or a bare path; ValueError."""
    text = text.strip()
    try:
        payload = json.loads(text) if text.startswith("{") else {"paths": [text]}
        paths = payload.get("paths", [payload["path"]] if "path" in payload else None)
    except AttributeError:
        paths = None
    if not isinstance(paths, list) or not paths or not all(isinstance(p, str) for p in paths):
        raise ValueError("a request is {\"paths\": [FILE, ...]} (the files of one task) or a bare path")
    return paths


class LearnerQueue:
    def __init__(self, log: Any):
        self.log = log
        self.state = STARTING
        self.counts: Counter[str] = Counter()
        self.refused: Counter[str] = Counter({r: 0 for r in REASONS})
        self.last_error = ""
        self.learned: list[dict[str, Any]] = []    # ledger: position, spec, paths, checkpoint
        self.pending: list[dict[str, Any]] = []    # ledger: paths, spec, source (the job in progress first)
        self.job: dict[str, Any] | None = None     # {id, entry, started, progress, position}
        self._job_ids = 0
        self.run_dir = Path()

    def error(self, message: str) -> None:
        self.last_error = message
        self.log.error(message)

    # The ledger

    def load(self, run_dir: Path) -> None:
        """Learned tasks and the queue from `run_dir`'s ledger, reconciled with the checkpoints on disk."""
        self.run_dir = run_dir
        self.learned, self.pending, problems = load_ledger(run_dir)
        for problem in problems:
            self.log.error(problem)
        self.save()

    def save(self) -> None:
        try:
            save_ledger(self.run_dir, self.learned, self.pending)
        except OSError as exc:
            self.error(f"cannot write {self.run_dir / LEDGER}: {exc}")

    # Requests

    def request(self, paths: Sequence[str], source: str, roots: Sequence[str], quiet_duplicate: bool = False) -> bool:
        """Queue the files of one task if they pass the path rule and the task is new; False otherwise."""
        resolved, specs = [], []
        for path in paths:
            try:
                if source == "stream":   # written by this node: not from a message
                    p, spec = Path(path), dataset_spec(Path(path))
                else:
                    p, spec = finished_dataset(path, roots)
            except PathRefused as exc:
                self.refused[exc.reason] += 1
                self.log.warning(f"refused dataset path from {source} ({exc.reason}): {exc}")
                return False
            resolved.append(p)
            specs.append(spec)
        if any(s != specs[0] for s in specs):
            self.counts["bad_requests"] += 1
            self.log.warning(f"refused a {source}: the files hold different tasks "
                             f"({', '.join(s.describe() for s in specs)}); one request is one task")
            return False
        spec, files = specs[0].to_dict(), [str(p) for p in resolved]
        for entry in self.learned + self.pending:
            if entry["spec"] == spec:   # one task is learned once: a repeat or another file of it is not
                if not quiet_duplicate:
                    self.counts["duplicates"] += 1
                    if files != entry.get("paths"):
                        where = (f"was learned already (task {entry['position']}, {entry['checkpoint']})"
                                 if "checkpoint" in entry else "is queued already")
                        self.log.info(f"{specs[0].describe()} {where}: {files} not learned again")
                return False
        self.pending.append({"paths": files, "spec": spec, "source": source})
        self.save()
        self.log.info(f"queued {specs[0].describe()} from {source}: {files}")
        return True

    # Jobs

    def next_job(self, p: LearnerParams, setup: dict[str, Any]) -> dict[str, Any] | None:
        """The worker's next `learn` command (the job now in progress), or None with nothing queued or a job
        running."""
        if self.job is not None or not self.pending:
            return None
        entry, position = self.pending[0], len(self.learned)
        length = p.sequence_length
        request = {"run_dir": str(p.run_dir), "paths": entry["paths"], "method": setup["method"], "config": p.config,
                   "overrides": setup["overrides"], "old_paths": [e.get("paths", []) for e in self.learned],
                   "final": bool(length and position == length - 1), "tensorboard": bool(p.tensorboard)}
        self._job_ids += 1
        self.job = {"id": self._job_ids, "entry": entry, "started": time.monotonic(), "progress": {},
                    "position": position}
        self.state = LEARNING
        self.log.info(f"learning task {position}: {TaskSpec.from_dict(entry['spec']).describe()} from "
                      f"{entry['paths']}")
        return {"cmd": "learn", "job": self._job_ids, "request": request}

    def on_job_event(self, event: dict[str, Any]) -> dict[str, Any] | None:
        """A worker event of the job in progress; the newly learned entry, to announce."""
        kind = event.get("event")
        if self.job is None or event.get("job") != self.job["id"]:
            return None
        if kind == "progress":
            self.job["progress"] = {k: v for k, v in event.items() if k not in ("event", "job")}
        elif kind == "log":
            self.log.info(event.get("text", ""))
        elif kind == "done":
            return self.finish_job(result=event["result"])
        elif kind == "cancelled":
            self.finish_job(cancelled=True)
        elif kind == "error":
            self.finish_job(error=event.get("message", "unknown error"))
        return None

    def finish_job(self, result: dict[str, Any] | None = None, error: str = "",
                   cancelled: bool = False) -> dict[str, Any] | None:
        """The job in progress ended; the newly learned entry, to announce."""
        job, self.job = self.job, None
        entry = job["entry"]
        describe = TaskSpec.from_dict(entry["spec"]).describe()
        if entry in self.pending:
            self.pending.remove(entry)
        self.state = IDLE
        seconds = time.monotonic() - job["started"]
        learned = None
        if cancelled:
            self.counts["cancelled"] += 1
            self.log.warning(f"learning {describe} cancelled after {seconds:.1f} s; its last phase checkpoint is "
                             "kept (a new request for the same files resumes it)")
        elif error:
            self.counts["failed"] += 1
            self.error(f"learning {describe} failed: {error}")
        elif result["status"] == "known":
            self.counts["duplicates"] += 1
            self.log.info(f"{describe} is task {result['position']} of {result['checkpoint']} already")
        else:
            self.counts["learned"] += 1
            self.last_error = ""
            learned = {"position": result["position"], "spec": result["spec"], "paths": entry["paths"],
                       "checkpoint": result["checkpoint"], "source": entry["source"], "seconds": result["seconds"],
                       "resumed_phases": result["resumed_phases"]}
            self.learned.append(learned)
            resumed = f" (resumed after {result['resumed_phases']})" if result["resumed_phases"] else ""
            self.log.info(f"task {result['position']} learned in {seconds:.1f} s: {result['checkpoint']}{resumed}")
        self.save()
        return learned

    def announcement(self, entry: dict[str, Any], method: str, stamp_ns: int) -> dict[str, Any]:
        """The `checkpoint` announcement of a learned entry."""
        return {"path": entry["checkpoint"], "position": entry["position"], "num_tasks": len(self.learned),
                "method": method, "task_spec": entry["spec"], "tasks": [e["spec"] for e in self.learned],
                "dataset_paths": entry.get("paths", []), "checkpoints": [e["checkpoint"] for e in self.learned],
                "stamp_ns": stamp_ns}

    # Progress and diagnostics

    def progress(self) -> dict[str, Any]:
        out: dict[str, Any] = {"state": self.state, "learned": len(self.learned), "pending": len(self.pending),
                               "checkpoint": self.learned[-1]["checkpoint"] if self.learned else ""}
        if self.job is not None:
            out.update(self.job["progress"])
            out.update(job=self.job["id"], position=self.job["position"], task_spec=self.job["entry"]["spec"],
                       elapsed_s=round(time.monotonic() - self.job["started"], 1))
        return out

    def report(self, values: dict[str, Any], stream: StreamDatasets | None) -> tuple[str, int, dict[str, Any]]:
        """(message, level, values) of a /diagnostics status; `values`: the node's own ones."""
        prog = self.progress()
        values = {"state": self.state, "tasks_learned": len(self.learned), "queued": len(self.pending),
                  "checkpoint": prog["checkpoint"], **values, "last_error": self.last_error}
        if self.job is not None:
            values.update({k: prog.get(k) for k in ("position", "phase", "what", "step", "total", "loss", "rate",
                                                     "phase_eta_s", "eta_s", "elapsed_s")})
            values["task"] = TaskSpec.from_dict(self.job["entry"]["spec"]).describe()
        if stream is not None:
            values.update(stream.report())
        values.update({f"refused_{k}": v for k, v in self.refused.items()})
        values["refused_total"] = sum(self.refused.values())
        values.update({k: self.counts[k] for k in ("learned", "duplicates", "failed", "cancelled", "bad_requests",
                                                    "streams")})
        dropped = values.get("stream_rejected", 0) or values.get("stream_dropped_no_task", 0)
        level = 2 if self.last_error else (1 if values["refused_total"] or self.counts["bad_requests"] or dropped
                                           else 0)
        if self.job is not None:
            step = f" {prog.get('step')}/{prog.get('total')}" if prog.get("total") else ""
            message = f"learning task {self.job['position']}: {prog.get('phase', 'starting')}{step}"
        else:
            message = self.last_error or self.state
        return message, level, values


class StreamDatasets:
    """Stream mode: `messages` takes (kind, raw message, stamp_ns) as the subscriptions receive them (kind 0: a
    task message, 1: a transition); `drain` writes them into one dataset file per task (core/data/recording.py)
    and gives the files finished, a task's file once its task changes or after `idle_timeout_s` without a
    transition."""

    TASK, TRANSITION = 0, 1

    def __init__(self, output_dir: Path, task_topic: str, transition_topic: str, log: Any):
        self.messages: deque[tuple[int, bytes, int]] = deque()
        self.output_dir, self._topics, self.log = output_dir, (task_topic, transition_topic), log
        self._finished: list[str] = []
        self._last_task_msg: bytes | None = None  # the newest task message, raw
        self._resume_task: bytes | None = None    # ... to start the file of a stream that resumes after idling
        self._last_transition = 0.0
        self.recording = self._start()

    def _start(self):
        from cugro_ros.core.data.recording import Recording, RecordingConfig

        config = RecordingConfig(output_dir=str(self.output_dir),
                                 file_pattern="stream_task{index:03d}_{family}_{stamp}.mcap",
                                 task_topic=self._topics[0], transition_topic=self._topics[1])
        return Recording(config, on_finished=lambda info: self._finished.append(str(info["path"])),
                         log=lambda text: self.log.info(f"stream: {text}"))

    def move_to(self, output_dir: Path) -> None:
        """Where the next file goes (read when the recording opens it)."""
        self.output_dir = output_dir
        self.recording.config.output_dir = str(output_dir)

    def drain(self, idle_timeout_s: float) -> list[str]:
        """Write what arrived; the dataset files finished since the last call."""
        batch: list[bytes] = []
        times: list[int] = []
        rec = self.recording

        def transitions() -> None:
            if self._resume_task is not None and rec.current is None:
                # The stream of the task whose file the idle timeout finished goes on: its spec is latched
                # and will not come again, so the new file starts from it (nothing dropped as task-less).
                rec.on_task(self._resume_task, times[0])
            self._resume_task = None
            rec.on_transitions(batch, times)

        while self.messages:
            kind, data, stamp = self.messages.popleft()
            if kind == self.TRANSITION:
                batch.append(data)
                times.append(stamp)
                continue
            if batch:
                transitions()
                batch, times = [], []
            rec.on_task(data, stamp)
            self._last_task_msg, self._resume_task = data, None
        if batch:
            transitions()
            self._last_transition = time.monotonic()
        rec.tick()
        current = rec.current
        if (current is not None and current.count and rec.draining is None
                and time.monotonic() - self._last_transition > idle_timeout_s):
            self.log.info(f"stream: no transition for {idle_timeout_s:g} s: {current.spec.describe()} ends")
            rec.close()                  # finishes the file ...
            self.recording = self._start()  # ... and a fresh recording takes what comes next
            self._resume_task = self._last_task_msg
        finished, self._finished = self._finished, []
        return finished

    def report(self) -> dict[str, Any]:
        rec = self.recording
        values: dict[str, Any] = {}
        if rec.current is not None:
            values["stream_task"] = rec.current.spec.describe()
            values["stream_transitions"] = rec.current.count
        values["stream_rejected"] = rec.stats.rejected       # malformed or non-finite transitions
        values["stream_dropped_no_task"] = rec.stats.dropped_no_task
        return values

    def close(self) -> list[str]:
        """Finish the open file; the files finished (to queue: a restarted learner learns them)."""
        self.recording.close()
        finished, self._finished = self._finished, []
        return finished
