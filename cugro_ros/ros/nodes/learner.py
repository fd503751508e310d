"""The `learner` node: CuGRO learns each new task from its finished dataset, off the executor, and
announces every new checkpoint.

    ros2 run cugro_ros learner --ros-args -p config:=cpu -p checkpoint_dir:=runs/ckpt -p dataset_roots:="['datasets']"

Inputs (names relative, see docs/pipeline.md):

- `dataset` (std_msgs/String JSON, latched): the recorder's announcement of a finished file
  (`path`, `task_spec`, ..., `datasets`: every file it finished so far, so a late or restarted
  learner catches up on all of them, in order);
- `~/learn` (std_msgs/String): an explicit request, `{"paths": [FILE, ...]}` (the files of one task)
  or a bare path;
- `mode: stream`: `task` and `transition` (raw CDR) are buffered per task into a dataset file in
  `stream_dir` (core/data/recording.py, the recorder's logic), which is learned when the task
  changes or no transition came for `stream_idle_timeout_s`: `cugro replay` of recorded files
  feeds it like a live robot.

Each new task (by task spec: an announcement of a task already learned or queued does not train
again) is learned, in arrival order and exactly once, by `runs.learn_job` in a worker
process, so the executor keeps answering while torch trains. The node resumes from its last
checkpoint after a restart: the run directory holds `task_NN/` checkpoints and a ledger
(`learner_state.json`) of what was learned from which files and what is still queued; a phase
checkpoint of a killed task is resumed.

Outputs: `checkpoint` (std_msgs/String JSON, latched: path, position, tasks...), `~/progress`
(JSON: phase, step, total, loss, rate, ETA, at least every `progress_period_s`), `/diagnostics`.
`~/cancel` (std_srvs/Trigger) stops the task being learned; no checkpoint is announced, so the
policy node keeps serving the previous one.

Paths that arrive in messages must lie inside `dataset_roots` and be finished dataset files
(runs/paths.py); refusals are logged and counted by reason.
"""

from __future__ import annotations

import json
import queue
import sys
import time
from collections import Counter, deque
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from cugro_ros.core.profiles import ConfigError
from cugro_ros.core.tasks import TaskSpec, TaskSpecError
from cugro_ros.ros import common
from cugro_ros.runs.learn_job import Worker
from cugro_ros.runs.learner_setup import LEARNING_PARAMS, MODES, LearnerParams, check_params
from cugro_ros.runs.paths import REASONS, PathRefused, dataset_spec, finished_dataset
from cugro_ros.runs.run_dir import LEDGER, load_ledger, save_ledger

LEARN_TOPIC = "~/learn"
PROGRESS_TOPIC = "~/progress"
POLL_PERIOD_S = 0.05
REQUEST_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_LAST)


READ_ONLY = ("mode", "stream_queue_depth", "progress_period_s", "diagnostics_period_s")


# --------------------------------------------------------------------------------------------
# The node


class LearnerNode(Node):
    IDLE, LEARNING, CANCELLING, STARTING = "idle", "learning", "cancelling", "starting worker"

    def __init__(self, **node_kwargs: Any):
        super().__init__("learner", **node_kwargs)
        self.recording = None                      # shutdown() reads both, also when a parameter is refused
        self.worker: Worker | None = None
        try:
            self._node_params = self._declare_parameters()
            self._setup = check_params(self._params)
        except Exception:
            self.destroy_node()
            raise
        self._node_params.watch(check=self._check_request, apply=self._after_set_parameters)
        self._last_announcement: String | None = None
        self._last_task_msg: bytes | None = None     # stream mode: the newest task message, raw
        self._resume_task: bytes | None = None       # ... to start the file of a stream that resumes after idling

        self.counts: Counter[str] = Counter()
        self.refused: Counter[str] = Counter({r: 0 for r in REASONS})
        self.last_error = ""
        self.learned: list[dict[str, Any]] = []    # ledger: position, spec, paths, checkpoint
        self.pending: list[dict[str, Any]] = []    # ledger: paths, spec, source (the job in progress first)
        self.job: dict[str, Any] | None = None     # {id, entry, started, progress}
        self._job_ids = 0
        self.state = self.STARTING
        self._load_ledger()

        self._checkpoint_pub = self.create_publisher(String, common.CHECKPOINT_TOPIC, common.LATCHED_QOS)
        self._progress_pub = self.create_publisher(String, PROGRESS_TOPIC, 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(String, common.DATASET_TOPIC, self._on_dataset, common.ANNOUNCEMENT_QOS)
        self.create_subscription(String, LEARN_TOPIC, self._on_learn_request, REQUEST_QOS)
        self.create_service(Trigger, "~/cancel", self._on_cancel)
        self._stream: deque[tuple[int, bytes, int]] = deque()
        if self._params.mode == "stream":
            self._last_stream_time = 0.0
            self._start_recording()
            stream_qos = QoSProfile(depth=self._params.stream_queue_depth, reliability=ReliabilityPolicy.RELIABLE,
                                    durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
            self.create_subscription(String, common.TASK_TOPIC,
                                     lambda data: self._stream.append((0, data, common.stamp_ns(self))),
                                     common.LATCHED_QOS, raw=True,
                                     qos_overriding_options=QoSOverridingOptions.with_default_policies())
            self.create_subscription(Float64MultiArray, common.TRANSITION_TOPIC,
                                     lambda data: self._stream.append((1, data, common.stamp_ns(self))), stream_qos,
                                     raw=True)
        self._start_worker()
        self._announce_latest()
        self._last_progress = 0.0
        self._diag_last = time.monotonic()
        common.wall_timer(self, POLL_PERIOD_S, self._on_poll)
        common.wall_timer(self, self._params.diagnostics_period_s, self._on_diagnostics)
        p = self._params
        self.get_logger().info(
            f"learner ready: method {self._setup['method']}, config '{p.config}'"
            + (f" + {list(p.config_overrides)}" if p.config_overrides else "")
            + f", checkpoints in {p.run_dir} ({len(self.learned)} task(s) learned, {len(self.pending)} queued), "
            f"mode {p.mode}, datasets accepted inside {[str(Path(r).absolute()) for r in p.dataset_roots]}")

    # ---------------------------------------------------------------------------------------
    # Parameters

    @property
    def _params(self) -> LearnerParams:
        return self._node_params.values

    def _declare_parameters(self) -> common.NodeParameters[LearnerParams]:
        d = LearnerParams()
        docs = {
            "method": "cugro (the paper; mu(a | s, k) where the profile says so), cugro_paper (mu(a | s) always), "
                      "no_distill, noise, oracle or finetune",
            "config": "learner profile (config/learner_<name>.yaml: test, cpu, paper) or a YAML file",
            "config_overrides": "dotted config overrides applied to the profile, e.g. ['critic.steps=500']",
            "checkpoint_dir": "run directory: task_NN/ checkpoints and the learner_state.json ledger; an existing "
                              "one is continued (its method and config must match)",
            "dataset_roots": "directories inside which dataset paths from messages are accepted",
            "mode": "datasets: learn announced/requested dataset files; stream: also buffer the task and "
                    "transition topics per task into dataset files and learn those",
            "learn_announced": "learn the files announced on `dataset` (false: explicit ~/learn requests only)",
            "sequence_length": "known number of tasks (0: open-ended); the last one may skip the state model",
            "stream_dir": "stream mode: where buffered streams are written ('' = CHECKPOINT_DIR/streams)",
            "stream_idle_timeout_s": "stream mode: a task's stream ends after this long without a transition",
            "stream_queue_depth": "stream mode: KEEP_LAST depth of the RELIABLE transition subscription",
            "progress_period_s": "seconds between ~/progress messages",
            "diagnostics_period_s": "seconds between /diagnostics reports",
            "tensorboard": "every phase's loss as TensorBoard scalars under CHECKPOINT_DIR/tensorboard/",
        }
        ranges = {"sequence_length": (0, 10**6), "stream_queue_depth": (1, 10**6),
                  "stream_idle_timeout_s": (0.01, 3600.0), "progress_period_s": (0.01, 60.0),
                  "diagnostics_period_s": (0.01, 3600.0)}
        return common.NodeParameters(self, d, docs, ranges, read_only=READ_ONLY,
                                     constraints={"mode": " | ".join(MODES)})

    def _check_request(self, new: LearnerParams, changes: dict[str, Any]) -> dict[str, Any]:
        busy = sorted(set(changes) & set(LEARNING_PARAMS))
        if self.job is not None and busy:
            raise ConfigError(f"a task is being learned: {busy} cannot change now (call ~/cancel first or wait)")
        return check_params(new)

    def _after_set_parameters(self, old: LearnerParams, new: LearnerParams, setup: dict[str, Any],
                              _names: set[str]) -> None:
        self._setup = setup
        if self._params.run_dir != old.run_dir:
            self._load_ledger()
            self._announce_latest()
            self.get_logger().info(f"checkpoint_dir is now {self._params.run_dir} "
                                   f"({len(self.learned)} task(s) learned)")
        if self._params.stream_path != old.stream_path and self.recording is not None:
            # Read when the recording opens its next file, so that `stream_dir` tells where streams go.
            self.recording.config.output_dir = str(self._params.stream_path)
        if self._params.learn_announced and not old.learn_announced and self._last_announcement is not None:
            self._on_dataset(self._last_announcement)

    # ---------------------------------------------------------------------------------------
    # Ledger

    @property
    def ledger_path(self) -> Path:
        return self._params.run_dir / LEDGER

    def _load_ledger(self) -> None:
        """Learned tasks and the queue from the ledger, reconciled with the checkpoints on disk."""
        self.learned, self.pending, problems = load_ledger(self._params.run_dir)
        for problem in problems:
            self.get_logger().error(problem)
        self._save_ledger()

    def _save_ledger(self) -> None:
        try:
            save_ledger(self._params.run_dir, self.learned, self.pending)
        except OSError as exc:
            self._error(f"cannot write {self.ledger_path}: {exc}")

    # ---------------------------------------------------------------------------------------
    # Requests

    def _on_dataset(self, msg: String) -> None:
        self._last_announcement = msg      # kept: turning learn_announced on later learns what it lists
        if not self._params.learn_announced:
            return
        try:
            payload = json.loads(msg.data)
            if not isinstance(payload, dict) or not isinstance(payload.get("path"), str):
                raise ValueError("an announcement is a JSON object with a string 'path'")
            listed = payload.get("datasets", [])
            if not isinstance(listed, list):
                raise ValueError("'datasets' must be a list of paths")
        except ValueError as exc:
            self.counts["bad_requests"] += 1
            self.get_logger().warning(f"ignored a bad announcement on '{common.DATASET_TOPIC}': {exc}")
            return
        # Every file finished so far, in order, then the announced one: a restarted learner catches up.
        paths = [p for p in listed if isinstance(p, str) and p != payload["path"]] + [payload["path"]]
        for path in paths:
            self.request([path], source="announcement", quiet_duplicate=path != payload["path"])

    def _on_learn_request(self, msg: String) -> None:
        text = msg.data.strip()
        try:
            payload = json.loads(text) if text.startswith("{") else {"paths": [text]}
            paths = payload.get("paths", [payload["path"]] if "path" in payload else None)
            if not isinstance(paths, list) or not paths or not all(isinstance(p, str) for p in paths):
                raise ValueError("a request is {\"paths\": [FILE, ...]} (the files of one task) or a bare path")
        except (ValueError, AttributeError) as exc:
            self.counts["bad_requests"] += 1
            self.get_logger().warning(f"ignored a bad request on '{LEARN_TOPIC}': {exc}")
            return
        self.request(paths, source="request")

    def request(self, paths: list[str], source: str, quiet_duplicate: bool = False) -> bool:
        """Queue the files of one task if they pass the path rule and the task is new; False otherwise."""
        resolved, specs = [], []
        for path in paths:
            try:
                if source == "stream":   # written by this node: not from a message
                    p = Path(path)
                    resolved.append(p)
                    specs.append(dataset_spec(p))
                else:
                    p, spec = finished_dataset(path, self._params.dataset_roots)
                    resolved.append(p)
                    specs.append(spec)
            except PathRefused as exc:
                self.refused[exc.reason] += 1
                self.get_logger().warning(f"refused dataset path from {source} ({exc.reason}): {exc}")
                return False
        if any(s != specs[0] for s in specs):
            self.counts["bad_requests"] += 1
            self.get_logger().warning(f"refused a {source}: the files hold different tasks "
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
                        self.get_logger().info(f"{specs[0].describe()} {where}: {files} not learned again")
                return False
        self.pending.append({"paths": files, "spec": spec, "source": source})
        self._save_ledger()
        self.get_logger().info(f"queued {specs[0].describe()} from {source}: {files}")
        return True

    def _on_cancel(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.job is None:
            response.success, response.message = False, "no task is being learned"
            return response
        self.job["cancel"] = True
        self.state = self.CANCELLING
        self.worker.send({"cmd": "cancel", "job": self.job["id"]})
        describe = TaskSpec.from_dict(self.job["entry"]["spec"]).describe()
        response.success, response.message = True, f"cancelling {describe}; the previous checkpoint stays in service"
        return response

    # ---------------------------------------------------------------------------------------
    # Worker and jobs

    def _start_worker(self) -> None:
        self.worker = Worker(lambda text: self.get_logger().warning(text))
        self.state = self.STARTING
        self.get_logger().info(f"learning worker process {self.worker.pid} starting")

    def _start_next_job(self) -> None:
        entry = self.pending[0]
        position = len(self.learned)
        length = self._params.sequence_length
        p, setup = self._params, self._setup
        request = {"run_dir": str(p.run_dir), "paths": entry["paths"], "method": setup["method"], "config": p.config,
                   "overrides": setup["overrides"], "old_paths": [e.get("paths", []) for e in self.learned],
                   "final": bool(length and position == length - 1), "tensorboard": bool(p.tensorboard)}
        self._job_ids += 1
        self.job = {"id": self._job_ids, "entry": entry, "started": time.monotonic(), "progress": {},
                    "position": position}
        if not self.worker.send({"cmd": "learn", "job": self._job_ids, "request": request}):
            self._error("the learning worker is not reachable")
            return
        self.state = self.LEARNING
        self.get_logger().info(f"learning task {position}: {TaskSpec.from_dict(entry['spec']).describe()} from "
                               f"{entry['paths']}")

    def _on_poll(self) -> None:
        if self.recording is not None:
            self._drain_stream()
        while self.worker is not None:
            try:
                event = self.worker.events.get_nowait()
            except queue.Empty:
                break
            self._on_worker_event(event)
        if self.worker is not None and self.worker.ready and self.job is None and self.pending:
            self._start_next_job()
        now = time.monotonic()
        if now - self._last_progress >= self._params.progress_period_s:
            self._last_progress = now
            self._progress_pub.publish(common.json_msg(self.progress()))

    def _on_worker_event(self, event: dict[str, Any]) -> None:
        kind = event.get("event")
        if kind == "ready":
            self.worker.ready = True
            if self.job is None:
                self.state = self.IDLE
            self.get_logger().info(f"learning worker {event.get('pid')} ready")
            return
        if kind == "exit":
            code = self.worker.proc.wait()
            if self.job is not None:
                self._finish_job(error=f"the learning worker exited (code {code}) while learning")
            self.get_logger().error(f"learning worker exited with code {code}; starting a new one")
            self._start_worker()
            return
        if self.job is None or event.get("job") != self.job["id"]:
            return
        if kind == "progress":
            self.job["progress"] = {k: v for k, v in event.items() if k not in ("event", "job")}
        elif kind == "log":
            self.get_logger().info(event.get("text", ""))
        elif kind == "done":
            self._finish_job(result=event["result"])
        elif kind == "cancelled":
            self._finish_job(cancelled=True)
        elif kind == "error":
            self._finish_job(error=event.get("message", "unknown error"))

    def _finish_job(self, result: dict[str, Any] | None = None, error: str = "", cancelled: bool = False) -> None:
        job, self.job = self.job, None
        entry = job["entry"]
        describe = TaskSpec.from_dict(entry["spec"]).describe()
        if entry in self.pending:
            self.pending.remove(entry)
        self.state = self.IDLE
        seconds = time.monotonic() - job["started"]
        if cancelled:
            self.counts["cancelled"] += 1
            self.get_logger().warning(f"learning {describe} cancelled after {seconds:.1f} s; its last phase checkpoint "
                                   "is kept (a new request for the same files resumes it)")
        elif error:
            self.counts["failed"] += 1
            self._error(f"learning {describe} failed: {error}")
        elif result["status"] == "known":
            self.counts["duplicates"] += 1
            self.get_logger().info(f"{describe} is task {result['position']} of {result['checkpoint']} already")
        else:
            self.counts["learned"] += 1
            self.last_error = ""
            self.learned.append({"position": result["position"], "spec": result["spec"], "paths": entry["paths"],
                                 "checkpoint": result["checkpoint"], "source": entry["source"],
                                 "seconds": result["seconds"], "resumed_phases": result["resumed_phases"]})
            resumed = f" (resumed after {result['resumed_phases']})" if result["resumed_phases"] else ""
            self.get_logger().info(f"task {result['position']} learned in {seconds:.1f} s: "
                                   f"{result['checkpoint']}{resumed}")
            self._announce(self.learned[-1])
        self._save_ledger()

    def _announce(self, entry: dict[str, Any]) -> None:
        payload = {"path": entry["checkpoint"], "position": entry["position"], "num_tasks": len(self.learned),
                   "method": self._setup["method"], "task_spec": entry["spec"],
                   "tasks": [e["spec"] for e in self.learned], "dataset_paths": entry.get("paths", []),
                   "checkpoints": [e["checkpoint"] for e in self.learned], "stamp_ns": common.stamp_ns(self)}
        self._checkpoint_pub.publish(common.json_msg(payload))

    def _announce_latest(self) -> None:
        if self.learned:
            self._announce(self.learned[-1])

    def _error(self, message: str) -> None:
        self.last_error = message
        self.get_logger().error(message)

    # ---------------------------------------------------------------------------------------
    # Stream mode

    def _start_recording(self) -> None:
        from cugro_ros.core.data.recording import Recording, RecordingConfig

        config = RecordingConfig(output_dir=str(self._params.stream_path),
                                 file_pattern="stream_task{index:03d}_{family}_{stamp}.mcap",
                                 task_topic=self.resolve_topic_name(common.TASK_TOPIC),
                                 transition_topic=self.resolve_topic_name(common.TRANSITION_TOPIC))
        self.recording = Recording(config, on_finished=self._on_stream_finished,
                                   log=lambda text: self.get_logger().info(f"stream: {text}"))

    def _drain_stream(self) -> None:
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

        while self._stream:
            kind, data, stamp = self._stream.popleft()
            if kind == 1:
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
            self._last_stream_time = time.monotonic()
        rec.tick()
        current = rec.current
        if (current is not None and current.count and rec.draining is None
                and time.monotonic() - self._last_stream_time > self._params.stream_idle_timeout_s):
            self.get_logger().info(f"stream: no transition for {self._params.stream_idle_timeout_s:g} s: "
                                   f"{current.spec.describe()} ends")
            rec.close()            # finishes the file (-> _on_stream_finished) ...
            self._start_recording()  # ... and a fresh recording takes what comes next
            self._resume_task = self._last_task_msg

    def _on_stream_finished(self, info: dict[str, Any]) -> None:
        self.counts["streams"] += 1
        self.request([str(info["path"])], source="stream")

    # ---------------------------------------------------------------------------------------
    # Progress and diagnostics

    def progress(self) -> dict[str, Any]:
        out: dict[str, Any] = {"state": self.state, "learned": len(self.learned), "pending": len(self.pending),
                               "checkpoint": self.learned[-1]["checkpoint"] if self.learned else ""}
        if self.job is not None:
            out.update(self.job["progress"])
            out.update(job=self.job["id"], position=self.job["position"], task_spec=self.job["entry"]["spec"],
                       elapsed_s=round(time.monotonic() - self.job["started"], 1))
        return out

    def _on_diagnostics(self) -> None:
        prog = self.progress()
        values: dict[str, Any] = {"state": self.state, "tasks_learned": len(self.learned), "queued": len(self.pending),
                                  "checkpoint": prog["checkpoint"], "method": self._setup["method"],
                                  "config": self._params.config, "mode": self._params.mode,
                                  "worker_pid": self.worker.pid if self.worker else "",
                                  "last_error": self.last_error}
        if self.job is not None:
            values.update({k: prog.get(k) for k in ("position", "phase", "what", "step", "total", "loss", "rate",
                                                     "phase_eta_s", "eta_s", "elapsed_s")})
            values["task"] = TaskSpec.from_dict(self.job["entry"]["spec"]).describe()
        if self.recording is not None and self.recording.current is not None:
            values["stream_task"] = self.recording.current.spec.describe()
            values["stream_transitions"] = self.recording.current.count
        if self.recording is not None:
            stats = self.recording.stats
            values["stream_rejected"] = stats.rejected       # malformed or non-finite transitions
            values["stream_dropped_no_task"] = stats.dropped_no_task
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
        self._diag_pub.publish(common.diagnostic_status(self, message, values, level))

    def shutdown(self) -> None:
        """Stop the worker (a running task keeps its last phase checkpoint) and finish a stream file."""
        if self.recording is not None:
            self.recording.close()
            self.recording = None
        if self.worker is not None:
            self.worker.stop()
            self.worker = None

    def destroy_node(self) -> None:
        self.shutdown()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Init, spin until SIGINT/SIGTERM, stop the worker, shut down cleanly."""
    return common.run_node("learner", LearnerNode, (ConfigError, TaskSpecError), 1, args=args)


if __name__ == "__main__":
    sys.exit(main())
