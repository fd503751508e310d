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
The parameters, the collector's report and the announcement are runs/recorder_setup.py, the file logic
and the writer thread core/data/recording.py. See docs/datasets.md.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray, String

from cugro_ros.core.data.dataset_format import qos_yaml
from cugro_ros.core.data.recording import Recording, RecordingConfig, ThreadedRecording
from cugro_ros.core.profiles import ConfigError
from cugro_ros.ros import common
from cugro_ros.ros.parameters import SpecParameters
from cugro_ros.runs.recorder_setup import (
    TOPIC_PARAMS,
    RecorderParams,
    announcement,
    check_params,
    recording_config,
    returns_report,
)

# Latched, depth 10 (not the publisher's 1): two task messages in a row (a switch right after a
# reset) must both reach the file logic.
TASK_QOS = common.ANNOUNCEMENT_QOS
GIL_SWITCH_INTERVAL_S = 0.001  # the executor thread waits at most this long for the writer to yield
ANNOUNCE_ACK_TIMEOUT_S = 2.0   # at exit: how long the last announcement waits for its subscribers' acknowledgements
FINISH_TIMEOUT_S = 60.0        # at exit: how long the writer thread may take over the backlog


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
        try:
            self.params = SpecParameters(self, RecorderParams, check_params, apply=self._on_parameters)
        except Exception:
            super().destroy_node()     # (nothing of this node's own to finish yet)
            raise
        p = self.params.values
        self._topics = {name: self.resolve_topic_name(getattr(p, name)) for name in TOPIC_PARAMS}
        self._stream_qos = QoSProfile(depth=p.queue_depth, reliability=ReliabilityPolicy.RELIABLE,
                                      durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
        # This node's own subscription QoS, next to the publishers' offers in each channel's metadata.
        self._channel_metadata = {self._topics[name]: {"cugro_subscription_qos": qos_yaml([qos_to_dict(qos)])}
                                  for name, qos in (("task_topic", TASK_QOS), ("transition_topic", self._stream_qos))}
        self._finished = False
        self._dataset_pub = self.create_publisher(String, p.dataset_topic, common.LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.recording = Recording(self._recording_config(p), on_finished=self._announce,
                                   endpoint_info=self._endpoint_info, log=self.get_logger().info)
        self.writer = ThreadedRecording(self.recording, log_error=self.get_logger().error)
        self.create_subscription(Float64MultiArray, p.transition_topic, self._on_transition, self._stream_qos,
                                 raw=True)
        self.create_subscription(String, p.task_topic, self._on_task, TASK_QOS, raw=True,
                                 qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self.create_subscription(String, p.returns_topic, self._on_returns, common.LATCHED_QOS)
        common.wall_timer(self, p.diagnostics_period_s, self._on_diagnostics)
        self.context.on_shutdown(self.finish)  # a context shut down under us still finishes the file
        self.get_logger().info(f"recording {self._topics['task_topic']} and {self._topics['transition_topic']} "
                               f"into {os.path.abspath(p.output_dir)}")

    def _recording_config(self, p: RecorderParams) -> RecordingConfig:
        return recording_config(p, self._topics["task_topic"], self._topics["transition_topic"],
                                self._channel_metadata)

    def _on_parameters(self, old: RecorderParams, new: RecorderParams, _derived: None, _names: frozenset[str]) -> None:
        self.recording.config = self._recording_config(new)   # read by the writer thread when it opens the next file

    # ---------------------------------------------------------------------------------------
    # Callbacks: stamp and queue, nothing else (the writer thread does the work)

    def _on_transition(self, data: bytes) -> None:
        self.writer.put_transition(data, common.stamp_ns(self))

    def _on_task(self, data: bytes) -> None:
        self.writer.put_task(data, common.stamp_ns(self))

    def _on_returns(self, msg: String) -> None:
        try:
            report = returns_report(msg.data)
        except ValueError as exc:
            self.get_logger().warning(f"ignored a returns report on {self._topics['returns_topic']}: {exc}")
            return
        self.writer.put_returns(report.spec, report.behavior_return, report.random_return,
                                finish=self.params.values.finish_on_report, transitions=report.transitions,
                                log_time=common.stamp_ns(self))

    # ---------------------------------------------------------------------------------------
    # Called from the writer thread

    def _endpoint_info(self, topic: str) -> tuple[list[dict[str, Any]], str | None]:
        """Offered QoS profiles and type hash of the topic's publishers (from the ROS graph)."""
        try:
            infos = self.get_publishers_info_by_topic(topic)
        except Exception:  # the graph may be gone during shutdown
            return [], None
        hashes = [str(i.topic_type_hash) for i in infos if str(i.topic_type_hash).startswith("RIHS01_")]
        return [qos_to_dict(i.qos_profile) for i in infos], (hashes[0] if hashes else None)

    def _announce(self, info: dict[str, Any]) -> None:
        try:
            self._dataset_pub.publish(common.json_msg(announcement(info, self.recording.stats.finished)))
        except Exception as exc:  # the context may already be shut down at exit
            self.get_logger().warning(f"could not announce {info['path']}: {exc}")

    # ---------------------------------------------------------------------------------------
    # Diagnostics and shutdown

    def stats(self) -> dict[str, Any]:
        return self.writer.stats()

    def _on_diagnostics(self) -> None:
        message, level, values = self.writer.report(time.monotonic())
        self._diag_pub.publish(common.diagnostic_status(self, message, values, level))

    def finish(self, timeout_s: float = FINISH_TIMEOUT_S) -> None:
        """Write out the backlog and finish every open file (idempotent)."""
        if self._finished:
            return
        self._finished = True
        if not self.writer.close(timeout_s):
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
