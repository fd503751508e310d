"""The `recorder` node: records the simulator's task and transition topics into one MCAP dataset
file per task, as the CDR bytes arrived.

    ros2 run cugro_ros recorder --ros-args -p output_dir:=datasets

- subscribes to `transition` (RELIABLE, KEEP_LAST `queue_depth`) and `task` (latched) with
  `raw=True`; the callbacks only stamp the bytes and queue them, a writer thread writes the
  files (core/data/recording.py decides which message goes to which file);
- opens a new file at every task switch and finishes the previous one; finishes the open file
  on SIGINT/SIGTERM and when the node is destroyed;
- takes the behavior/random returns of a task from the collector's JSON report
  (`returns_topic`, default `collector/done`) and writes them into that task's file; with
  `finish_on_report` (default) the report also ends the task: its file is finished once it holds
  the report's transition count, so the last task is announced without a stop;
- announces each finished file on the latched `dataset` topic (JSON: path, task spec,
  transition count, returns, every file finished so far);
- reports counts, rates, backlog and drops on `/diagnostics`.

Each channel's metadata records the publishers' offered QoS and type hash (from the graph) and
this node's subscription QoS. A killed recorder loses at most one chunk: `chunk_transitions`
transitions or `flush_period_s` of stream; `cugro dataset recover FILE` finishes such a file.
See docs/datasets.md.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import signal
import sys
import tempfile
import threading
import time
from collections import deque
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray, String

from cugro_ros.core.data.dataset_format import dataset_file_name, qos_yaml
from cugro_ros.core.data.mcap_writer import COMPRESSIONS
from cugro_ros.core.data.recording import Recording, RecordingConfig
from cugro_ros.core.finite import finite_or_none
from cugro_ros.core.profiles import ConfigError
from cugro_ros.core.tasks import TaskSpec, TaskSpecError, reference_tasks
from cugro_ros.ros import common

_TASK, _TRANSITION, _RETURNS = 0, 1, 2
WRITER_BATCH = 500        # the writer thread wakes for this many queued messages...
WRITER_PERIOD_S = 0.02    # ...or after this long
WRITER_MAX_BATCH = 20000  # and takes at most this many per step
# Latched, depth 10 (not the publisher's 1): two task messages in a row (a switch right after a
# reset) must both reach the file logic.
TASK_QOS = common.ANNOUNCEMENT_QOS
GIL_SWITCH_INTERVAL_S = 0.001  # the executor thread waits at most this long for the writer to yield
ANNOUNCE_ACK_TIMEOUT_S = 2.0   # at exit: how long the last announcement waits for its subscribers' acknowledgements


@dataclasses.dataclass(frozen=True)
class RecorderParams:
    """The node's parameters (described in `_declare_parameters` and docs/datasets.md)."""

    output_dir: str = "datasets"
    file_pattern: str = "task{index:03d}_{family}_{stamp}.mcap"
    compression: str = "zstd"
    chunk_transitions: int = 1000
    flush_period_s: float = 1.0
    drain_timeout_s: float = 2.0
    queue_depth: int = 10000
    max_pending: int = 100000
    task_topic: str = common.TASK_TOPIC
    transition_topic: str = common.TRANSITION_TOPIC
    returns_topic: str = "collector/done"
    finish_on_report: bool = True
    dataset_topic: str = common.DATASET_TOPIC
    diagnostics_period_s: float = 1.0


READ_ONLY = {"queue_depth", "task_topic", "transition_topic", "returns_topic", "dataset_topic",
             "diagnostics_period_s", "max_pending"}


def check_output_dir(path: str) -> None:
    """Create the directory if needed and prove it writable; raises ConfigError."""
    if not path:
        raise ConfigError("output_dir must not be empty")
    try:
        os.makedirs(path, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".recorder-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"output_dir '{path}' is not a writable directory: {exc.strerror or exc}") from None


def check_params(p: RecorderParams) -> None:
    """The checks a descriptor's range cannot express; raises ConfigError naming the parameter."""
    if p.compression not in COMPRESSIONS:
        raise ConfigError(f"compression must be one of {list(COMPRESSIONS)}, got '{p.compression}'")
    try:
        dataset_file_name(reference_tasks("halfcheetah_vel", 1)[0], p.file_pattern, stamp="20250101-000000")
    except ValueError as exc:
        raise ConfigError(f"file_pattern: {exc}") from None
    for name in ("task_topic", "transition_topic", "returns_topic", "dataset_topic"):
        if not getattr(p, name):
            raise ConfigError(f"{name} must not be empty")
    check_output_dir(p.output_dir)


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """rclpy QoS -> the policy dict rosbag2's offered_qos_profiles YAML is written from."""
    def duration(d) -> dict[str, int]:
        ns = min(int(d.nanoseconds), 2**63 - 1)
        return {"sec": ns // 10**9, "nsec": ns % 10**9}

    return {"history": qos.history.name.lower(), "depth": int(qos.depth),
            "reliability": qos.reliability.name.lower(), "durability": qos.durability.name.lower(),
            "deadline": duration(qos.deadline), "lifespan": duration(qos.lifespan),
            "liveliness": qos.liveliness.name.lower(),
            "liveliness_lease_duration": duration(qos.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions)}


class RecorderNode(Node):
    def __init__(self, **node_kwargs: Any):
        super().__init__("recorder", **node_kwargs)
        self._node_params = self._declare_parameters()
        p = self._params
        self._topics = {name: self.resolve_topic_name(getattr(p, name))
                        for name in ("task_topic", "transition_topic", "returns_topic", "dataset_topic")}
        self._stream_qos = QoSProfile(depth=p.queue_depth, reliability=ReliabilityPolicy.RELIABLE,
                                      durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
        self._queue: deque[tuple[int, Any, int]] = deque()
        self._received = 0
        self._announced: list[str] = []
        self._stop = threading.Event()
        self._finished = False
        self.recording = Recording(self._recording_config(p), on_finished=self._announce,
                                   endpoint_info=self._endpoint_info, log=self._log_from_writer)
        self._dataset_pub = self.create_publisher(String, p.dataset_topic, common.LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Float64MultiArray, p.transition_topic, self._on_transition, self._stream_qos,
                                 raw=True)
        self.create_subscription(String, p.task_topic, self._on_task, TASK_QOS, raw=True,
                                 qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self.create_subscription(String, p.returns_topic, self._on_returns, common.LATCHED_QOS)
        self._node_params.watch(check=lambda new, changes: check_params(new), apply=self._after_set_parameters)
        self._last_diag = (time.monotonic(), 0, 0)
        common.wall_timer(self, p.diagnostics_period_s, self._publish_diagnostics)
        self._writer = threading.Thread(target=self._writer_loop, name="recorder-writer", daemon=True)
        self._writer.start()
        self.context.on_shutdown(self.finish)  # a context shut down under us still finishes the file
        self.get_logger().info(f"recording {self._topics['task_topic']} and {self._topics['transition_topic']} "
                               f"into {os.path.abspath(p.output_dir)}")

    # ---------------------------------------------------------------------------------------
    # Parameters

    @property
    def _params(self) -> RecorderParams:
        return self._node_params.values

    def _declare_parameters(self) -> common.NodeParameters[RecorderParams]:
        d = RecorderParams()
        docs = {
            "output_dir": "directory for the dataset files; created if missing, must be writable",
            "file_pattern": "file name per task; fields {index} {family} {env_id} {stamp} (YYYYmmdd-HHMMSS); "
                            "an existing name gets a _N suffix",
            "compression": "chunk compression: zstd | lz4 | none",
            "chunk_transitions": "messages per MCAP chunk: the most a killed recorder loses",
            "flush_period_s": "the open chunk is written at least this often (bounds loss in time)",
            "drain_timeout_s": "after a task switch, how long the old file waits for its late transitions",
            "queue_depth": "KEEP_LAST depth of the RELIABLE transition subscription",
            "max_pending": "transitions kept while no task message has arrived yet (oldest dropped beyond)",
            "task_topic": "task spec topic (std_msgs/String JSON, latched)",
            "transition_topic": "transition topic (labelled std_msgs/Float64MultiArray)",
            "returns_topic": "JSON report with task, behavior_return, random_return (the collector's ~/done)",
            "finish_on_report": "a report on returns_topic ends its task: the task's file is finished and announced "
                                "once it holds the report's `transitions` (or after drain_timeout_s), so the last "
                                "task of a sequence is announced without stopping the recorder",
            "dataset_topic": "latched announcement of each finished dataset file (JSON)",
            "diagnostics_period_s": "seconds between /diagnostics reports",
        }
        ranges = {"chunk_transitions": (1, 10**7), "queue_depth": (1, 10**6), "max_pending": (0, 10**8),
                  "flush_period_s": (0.01, 3600.0), "drain_timeout_s": (0.0, 3600.0),
                  "diagnostics_period_s": (0.01, 3600.0)}
        parameters = common.NodeParameters(self, d, docs, ranges, read_only=READ_ONLY,
                                           constraints={"compression": " | ".join(COMPRESSIONS)})
        check_params(parameters.values)
        return parameters

    def _after_set_parameters(self, old: RecorderParams, new: RecorderParams, _derived: None, _names: set[str]) -> None:
        self.recording.config = self._recording_config(new)   # read by the writer thread when it opens the next file

    def _recording_config(self, p: RecorderParams) -> RecordingConfig:
        # Absolute, so that the announced paths mean the same file to every reader, whatever its working
        # directory or roots (a relative announcement was resolved against the learner's first root).
        return RecordingConfig(output_dir=os.path.abspath(os.path.expanduser(p.output_dir)),
                               file_pattern=p.file_pattern, compression=p.compression,
                               chunk_transitions=p.chunk_transitions, flush_period_s=p.flush_period_s,
                               drain_timeout_s=p.drain_timeout_s, max_pending=p.max_pending,
                               task_topic=self._topics["task_topic"],
                               transition_topic=self._topics["transition_topic"],
                               channel_metadata={  # this node's own subscription QoS, next to the offers
                                   self._topics["task_topic"]: {
                                       "cugro_subscription_qos": qos_yaml([qos_to_dict(TASK_QOS)])},
                                   self._topics["transition_topic"]: {
                                       "cugro_subscription_qos": qos_yaml([qos_to_dict(self._stream_qos)])}})

    # ---------------------------------------------------------------------------------------
    # Callbacks: stamp and queue, nothing else (the writer thread does the work)

    def _on_transition(self, data: bytes) -> None:
        self._queue.append((_TRANSITION, data, common.stamp_ns(self)))
        self._received += 1

    def _on_task(self, data: bytes) -> None:
        self._queue.append((_TASK, data, common.stamp_ns(self)))

    def _on_returns(self, msg: String) -> None:
        try:
            report = json.loads(msg.data)
            spec = TaskSpec.from_dict(report.get("task", report.get("task_spec")))
        except (json.JSONDecodeError, TaskSpecError, AttributeError) as exc:
            self.get_logger().warning(f"ignored a returns report on {self._topics['returns_topic']}: {exc}")
            return
        returns = (finite_or_none(report.get("behavior_return")), finite_or_none(report.get("random_return")))
        count = report.get("transitions")
        count = count if isinstance(count, int) and not isinstance(count, bool) and count >= 0 else None
        self._queue.append((_RETURNS, (spec, returns, count), common.stamp_ns(self)))

    # ---------------------------------------------------------------------------------------
    # The writer thread

    def _writer_loop(self) -> None:
        q, rec = self._queue, self.recording
        last = time.monotonic()
        while True:
            # Work in batches of at least WRITER_BATCH messages (or every WRITER_PERIOD_S): per-call
            # costs are paid once per batch, and the executor thread gets the GIL in between.
            if len(q) < WRITER_BATCH and time.monotonic() - last < WRITER_PERIOD_S and not self._stop.is_set():
                time.sleep(0.002)
                continue
            last = time.monotonic()
            if not q:
                if self._stop.is_set():
                    break
                self._guarded(rec.tick)
                continue
            payloads: list[bytes] = []
            times: list[int] = []
            for _ in range(min(len(q), WRITER_MAX_BATCH)):
                kind, data, stamp = q.popleft()
                if kind == _TRANSITION:
                    payloads.append(data)
                    times.append(stamp)
                    continue
                if payloads:
                    self._guarded(rec.on_transitions, payloads, times)
                    payloads, times = [], []
                if kind == _TASK:
                    self._guarded(rec.on_task, data, stamp)
                else:
                    spec, (behavior, random), count = data
                    self._guarded(functools.partial(rec.on_returns, finish=self._params.finish_on_report,
                                                    transitions=count), spec, behavior, random)
            if payloads:
                self._guarded(rec.on_transitions, payloads, times)
            self._guarded(rec.tick)
        self._guarded(rec.close)

    def _guarded(self, fn, *args) -> None:
        """Run one step of the writer; an unexpected error is logged and counted, the thread goes on."""
        try:
            fn(*args)
        except Exception as exc:  # a bug or an unforeseen I/O failure must not silently stop recording
            s = self.recording.stats
            s.last_error = f"{type(exc).__name__}: {exc}"
            if fn == self.recording.on_transitions:
                s.dropped_write_error += len(args[0])
            self.get_logger().error(f"recorder writer: {s.last_error}")

    def _endpoint_info(self, topic: str) -> tuple[list[dict[str, Any]], str | None]:
        """Offered QoS profiles and type hash of the topic's publishers (from the ROS graph)."""
        try:
            infos = self.get_publishers_info_by_topic(topic)
        except Exception:  # the graph may be gone during shutdown
            return [], None
        hashes = [str(i.topic_type_hash) for i in infos if str(i.topic_type_hash).startswith("RIHS01_")]
        return [qos_to_dict(i.qos_profile) for i in infos], (hashes[0] if hashes else None)

    def _log_from_writer(self, text: str) -> None:
        self.get_logger().info(text)

    def _announce(self, info: dict[str, Any]) -> None:
        self._announced.append(info["path"])
        payload = {"path": info["path"], "task_spec": info["task_spec"], "transitions": info["transitions"],
                   "behavior_return": finite_or_none(info["behavior_return"]),
                   "random_return": finite_or_none(info["random_return"]),
                   "seq_gaps": info["seq_gaps"], "rejected": info["rejected"],
                   "finished_unix_ns": info["finished_unix_ns"], "datasets": list(self._announced)}
        try:
            self._dataset_pub.publish(common.json_msg(payload))
        except Exception as exc:  # the context may already be shut down at exit
            self.get_logger().warning(f"could not announce {info['path']}: {exc}")

    # ---------------------------------------------------------------------------------------
    # Diagnostics

    def stats(self) -> dict[str, Any]:
        s = self.recording.stats
        current = self.recording.current
        live_gaps = (current.seq_gaps if current else 0) + (self.recording.draining.seq_gaps
                                                            if self.recording.draining else 0)
        return {"received": self._received, "written": s.written, "backlog": len(self._queue),
                "rejected": s.rejected, "rejected_tasks": s.rejected_tasks, "dropped_no_task": s.dropped_no_task,
                "dropped_write_error": s.dropped_write_error, "missing_by_seq": s.seq_gaps + live_gaps,
                "files_finished": s.files_finished, "current_file": str(current.path) if current else "",
                "current_transitions": current.count if current else 0, "last_error": s.last_error}

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        values = self.stats()
        t0, received0, written0 = self._last_diag
        dt = max(now - t0, 1e-9)
        values["rate_in_hz"] = round((values["received"] - received0) / dt, 1)
        values["rate_written_hz"] = round((values["written"] - written0) / dt, 1)
        self._last_diag = (now, values["received"], values["written"])
        level, message = 0, "recording" if values["current_file"] else "waiting for a task"
        if values["dropped_write_error"]:
            level, message = 2, "write errors: transitions lost"
        elif values["rejected"] or values["dropped_no_task"] or values["missing_by_seq"] or values["rejected_tasks"]:
            level, message = 1, "some transitions were rejected, dropped or are missing"
        self._diag_pub.publish(common.diagnostic_status(self, message, values, level))

    # ---------------------------------------------------------------------------------------
    # Shutdown

    def finish(self, timeout_s: float = 60.0) -> None:
        """Write out the backlog and finish every open file (idempotent)."""
        if self._finished:
            return
        self._finished = True
        self._stop.set()
        self._writer.join(timeout_s)
        if self._writer.is_alive():
            self.get_logger().error(f"the writer thread did not finish within {timeout_s} s")
        # A file finished on the way out is announced just before the process ends: wait (briefly) until every
        # matched subscriber has acknowledged the announcement, or it can die with the process undelivered.
        try:
            if not self._dataset_pub.wait_for_all_acked(Duration(seconds=ANNOUNCE_ACK_TIMEOUT_S)):
                self.get_logger().warning(f"the last announcement on {self._topics['dataset_topic']} was not "
                                          f"acknowledged within {ANNOUNCE_ACK_TIMEOUT_S} s by every subscriber")
        except Exception as exc:  # the context may already be shut down at exit
            self.get_logger().debug(f"no acknowledgement wait: {exc}")

    def destroy_node(self) -> None:
        self.finish()
        super().destroy_node()



def _events_executor() -> Executor:
    from rclpy.experimental import EventsExecutor  # about 3x the message rate of SingleThreadedExecutor

    return EventsExecutor()


def main(args: list[str] | None = None) -> int:
    """Init, spin until SIGINT/SIGTERM, finish the open file, exit 0 (2 on a bad parameter)."""
    # Our own handlers: the open file is finished and announced before the context goes down.
    stop = threading.Event()

    def make_node() -> RecorderNode:
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)  # (default 5 ms) keeps the callbacks timely
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        return RecorderNode()

    # spin_once in a loop (keep_spinning): EventsExecutor.spin() hangs in the pip Jazzy wheels.
    return common.run_node("recorder", make_node, (ConfigError,), 2, args=args,
                           error_label="invalid parameter",
                           init_kwargs={"signal_handler_options": SignalHandlerOptions.NO},
                           make_executor=_events_executor, keep_spinning=lambda node: not stop.is_set(),
                           before_destroy=lambda node: node.finish())


if __name__ == "__main__":
    sys.exit(main())
