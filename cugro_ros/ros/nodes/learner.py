"""The `learner` node: CuGRO learns each new task from its finished dataset, off the executor, and
announces every new checkpoint.

    ros2 run cugro_ros learner --ros-args -p config:=cpu -p checkpoint_dir:=runs/ckpt -p dataset_roots:="['datasets']"

Inputs (names relative, see docs/pipeline.md): `dataset` (the recorder's latched announcements; each lists
every file finished so far, so a late or restarted learner catches up), `~/learn` (an explicit request:
`{"paths": [FILE, ...]}` or a bare path) and, with `mode: stream`, `task` and `transition` (raw CDR),
buffered per task into dataset files and learned when the task changes or the stream idles: `cugro replay`
of recorded files feeds it like a live robot. Each new task (by task spec) is learned once, in arrival
order, by `runs.learn_job` in a worker process, so the executor keeps answering while torch trains; the
run directory's ledger lets a restarted node resume (runs/learner_queue.py keeps it). Outputs:
`checkpoint` (latched JSON announcements), `~/progress`, `/diagnostics`; `~/cancel` (std_srvs/Trigger)
stops the task being learned. Paths from messages must be finished dataset files inside `dataset_roots`
(runs/paths.py).
"""

from __future__ import annotations

import queue
import sys
import time
from collections.abc import Callable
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
from cugro_ros.ros.parameters import SpecParameters
from cugro_ros.runs import learner_queue
from cugro_ros.runs.learn_job import Worker
from cugro_ros.runs.learner_queue import CANCELLING, IDLE, STARTING, LearnerQueue, StreamDatasets
from cugro_ros.runs.learner_setup import LEARNING_PARAMS, LearnerParams, check_params

LEARN_TOPIC = "~/learn"
PROGRESS_TOPIC = "~/progress"
POLL_PERIOD_S = 0.05
REQUEST_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_LAST)


class LearnerNode(Node):
    def __init__(self, **node_kwargs: Any):
        super().__init__("learner", **node_kwargs)
        self.stream: StreamDatasets | None = None   # shutdown() reads both, also when a parameter is refused
        self.worker: Worker | None = None
        self.queue = LearnerQueue(self.get_logger())
        try:
            self.params = SpecParameters(self, LearnerParams, self._check, apply=self._on_parameters)
        except Exception:
            self.destroy_node()
            raise
        self._last_announcement: String | None = None
        p = self.params.values
        self.queue.load(p.run_dir)

        self._checkpoint_pub = self.create_publisher(String, common.CHECKPOINT_TOPIC, common.LATCHED_QOS)
        self._progress_pub = self.create_publisher(String, PROGRESS_TOPIC, 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(String, common.DATASET_TOPIC, self._on_dataset, common.ANNOUNCEMENT_QOS)
        self.create_subscription(String, LEARN_TOPIC, self._on_learn_request, REQUEST_QOS)
        self.create_service(Trigger, "~/cancel", self._on_cancel)
        if p.mode == "stream":
            self.stream = StreamDatasets(p.stream_path, self.resolve_topic_name(common.TASK_TOPIC),
                                         self.resolve_topic_name(common.TRANSITION_TOPIC), self.get_logger())
            stream_qos = QoSProfile(depth=p.stream_queue_depth, reliability=ReliabilityPolicy.RELIABLE,
                                    durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
            messages = self.stream.messages
            self.create_subscription(String, common.TASK_TOPIC,
                                     lambda data: messages.append((0, data, common.stamp_ns(self))),
                                     common.LATCHED_QOS, raw=True,
                                     qos_overriding_options=QoSOverridingOptions.with_default_policies())
            self.create_subscription(Float64MultiArray, common.TRANSITION_TOPIC,
                                     lambda data: messages.append((1, data, common.stamp_ns(self))), stream_qos,
                                     raw=True)
        self._start_worker()
        self._announce_latest()
        self._last_progress = 0.0
        common.wall_timer(self, POLL_PERIOD_S, self._on_poll)
        common.wall_timer(self, p.diagnostics_period_s, self._on_diagnostics)
        self.get_logger().info(
            f"learner ready: method {self._setup['method']}, config '{p.config}'"
            + (f" + {list(p.config_overrides)}" if p.config_overrides else "")
            + f", checkpoints in {p.run_dir} ({len(self.queue.learned)} task(s) learned, {len(self.queue.pending)} "
            f"queued), mode {p.mode}, datasets accepted inside {[str(Path(r).absolute()) for r in p.dataset_roots]}")

    # ---------------------------------------------------------------------------------------
    # Parameters

    @property
    def _setup(self) -> dict[str, Any]:
        return self.params.derived

    def _check(self, new: LearnerParams, changed: frozenset[str]) -> dict[str, Any]:
        busy = sorted(changed & set(LEARNING_PARAMS))
        if self.queue.job is not None and busy:
            raise ConfigError(f"a task is being learned: {busy} cannot change now (call ~/cancel first or wait)")
        return check_params(new, changed)

    def _on_parameters(self, old: LearnerParams, new: LearnerParams, _setup: dict[str, Any],
                       _names: frozenset[str]) -> None:
        if new.run_dir != old.run_dir:
            self.queue.load(new.run_dir)
            self._announce_latest()
            self.get_logger().info(f"checkpoint_dir is now {new.run_dir} ({len(self.queue.learned)} task(s) learned)")
        if new.stream_path != old.stream_path and self.stream is not None:
            self.stream.move_to(new.stream_path)   # so that `stream_dir` tells where streams go
        if new.learn_announced and not old.learn_announced and self._last_announcement is not None:
            self._on_dataset(self._last_announcement)

    # ---------------------------------------------------------------------------------------
    # Requests

    def _on_dataset(self, msg: String) -> None:
        self._last_announcement = msg      # kept: turning learn_announced on later learns what it lists
        if self.params.values.learn_announced:
            for path, quiet in self._paths(learner_queue.announced_paths, msg, "announcement", common.DATASET_TOPIC):
                self.request([path], source="announcement", quiet_duplicate=quiet)

    def _on_learn_request(self, msg: String) -> None:
        paths = self._paths(learner_queue.requested_paths, msg, "request", LEARN_TOPIC)
        if paths:
            self.request(paths, source="request")

    def _paths(self, parse: Callable[[str], list], msg: String, what: str, topic: str) -> list:
        """The files a message names (`parse`); none for a malformed one (counted, logged)."""
        try:
            return parse(msg.data)
        except ValueError as exc:
            self.queue.counts["bad_requests"] += 1
            self.get_logger().warning(f"ignored a bad {what} on '{topic}': {exc}")
            return []

    def request(self, paths: list[str], source: str, quiet_duplicate: bool = False) -> bool:
        """Queue the files of one task if they pass the path rule and the task is new; False otherwise."""
        return self.queue.request(paths, source, self.params.values.dataset_roots, quiet_duplicate)

    def _on_cancel(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        job = self.queue.job
        if job is None:
            response.success, response.message = False, "no task is being learned"
            return response
        job["cancel"] = True
        self.queue.state = CANCELLING
        self.worker.send({"cmd": "cancel", "job": job["id"]})
        describe = TaskSpec.from_dict(job["entry"]["spec"]).describe()
        response.success, response.message = True, f"cancelling {describe}; the previous checkpoint stays in service"
        return response

    # ---------------------------------------------------------------------------------------
    # Worker and jobs

    def _start_worker(self) -> None:
        self.worker = Worker(lambda text: self.get_logger().warning(text))
        self.queue.state = STARTING
        self.get_logger().info(f"learning worker process {self.worker.pid} starting")

    def _on_poll(self) -> None:
        if self.stream is not None:
            for path in self.stream.drain(self.params.values.stream_idle_timeout_s):
                self._on_stream_finished(path)
        while self.worker is not None:
            try:
                event = self.worker.events.get_nowait()
            except queue.Empty:
                break
            self._on_worker_event(event)
        if self.worker is not None and self.worker.ready:
            command = self.queue.next_job(self.params.values, self._setup)
            if command is not None and not self.worker.send(command):
                self.queue.error("the learning worker is not reachable")
        now = time.monotonic()
        if now - self._last_progress >= self.params.values.progress_period_s:
            self._last_progress = now
            self._progress_pub.publish(common.json_msg(self.queue.progress()))

    def _on_worker_event(self, event: dict[str, Any]) -> None:
        kind = event.get("event")
        if kind == "ready":
            self.worker.ready = True
            if self.queue.job is None:
                self.queue.state = IDLE
            self.get_logger().info(f"learning worker {event.get('pid')} ready")
        elif kind == "exit":
            code = self.worker.proc.wait()
            if self.queue.job is not None:
                self.queue.finish_job(error=f"the learning worker exited (code {code}) while learning")
            self.get_logger().error(f"learning worker exited with code {code}; starting a new one")
            self._start_worker()
        else:
            learned = self.queue.on_job_event(event)
            if learned is not None:
                self._announce(learned)

    def _announce(self, entry: dict[str, Any]) -> None:
        payload = self.queue.announcement(entry, self._setup["method"], common.stamp_ns(self))
        self._checkpoint_pub.publish(common.json_msg(payload))

    def _announce_latest(self) -> None:
        if self.queue.learned:
            self._announce(self.queue.learned[-1])

    def _on_stream_finished(self, path: str) -> None:
        self.queue.counts["streams"] += 1
        self.request([path], source="stream")

    # ---------------------------------------------------------------------------------------
    # Diagnostics and stop

    def _on_diagnostics(self) -> None:
        p = self.params.values
        message, level, values = self.queue.report(
            {"method": self._setup["method"], "config": p.config, "mode": p.mode,
             "worker_pid": self.worker.pid if self.worker else ""}, self.stream)
        self._diag_pub.publish(common.diagnostic_status(self, message, values, level))

    def shutdown(self) -> None:
        """Stop the worker (a running task keeps its last phase checkpoint) and finish a stream file."""
        if self.stream is not None:
            for path in self.stream.close():
                self._on_stream_finished(path)
            self.stream = None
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
