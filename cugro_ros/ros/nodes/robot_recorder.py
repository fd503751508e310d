"""The `robot_recorder` node: a robot's own standard topics recorded as a suite dataset.

    ros2 run cugro_ros robot_recorder --ros-args -p io_mapping:=robot.yaml -p task_file:=my_robot.yaml

It subscribes to every topic of the mapping (docs/mapping.md: the observation sources, the action
topic, the reward topic, the episode end; or `~/end_episode`, a std_srvs/Trigger, for a robot
that publishes no episode end) with reliable, volatile QoS (what a default publisher
offers), assembles transitions by the rule `cugro dataset import` applies to a bag (the same code,
core/bridge/transitions.py) and writes them as one task's dataset file, as the recorder writes it:
chunk by chunk, flushed every `flush_period_s`, so that a killed node loses at most that much and
`cugro dataset recover` finishes its file. Ctrl-C, or `max_transitions`, finishes the file; it is
announced on the latched `dataset` topic (a learner node learns it from there). Counts of messages,
transitions, episodes and dropped steps by reason go to /diagnostics.
"""

from __future__ import annotations

import sys
from functools import partial
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from std_srvs.srv import Trigger

from cugro_ros.core.profiles import ConfigError
from cugro_ros.ros import common
from cugro_ros.ros.parameters import SpecParameters
from cugro_ros.ros.standard_io import message_class
from cugro_ros.runs.robot_recorder import RobotRecorderParams, check_robot_recorder, open_recording


class RobotRecorderNode(Node):
    def __init__(self, **node_kwargs: Any):
        super().__init__("robot_recorder", **node_kwargs)
        try:
            self.params = SpecParameters(self, RobotRecorderParams, check_robot_recorder)
            self.setup = self.params.derived
            self.recording = open_recording(self.setup, self.params.values)
        except Exception:
            self.destroy_node()
            raise
        p = self.params.values
        self.summary: dict[str, Any] | None = None
        qos = QoSProfile(depth=p.queue_depth, reliability=common.CONTROL_QOS.reliability,
                         durability=common.CONTROL_QOS.durability)
        for topic, type_name in self.setup.mapping.topics():
            self.create_subscription(message_class(type_name, f"{self.setup.mapping.source}: {topic}"), topic,
                                     partial(self._on_message, topic), qos)
        self.create_service(Trigger, "~/end_episode", self._on_end_episode)
        self._dataset_pub = self.create_publisher(String, common.DATASET_TOPIC, common.LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        common.wall_timer(self, p.flush_period_s, self.recording.flush)
        common.wall_timer(self, p.diagnostics_period_s, self._on_diagnostics)
        self.get_logger().info(f"recording {self.setup.spec.describe()} from {len(self.setup.mapping.topics())} "
                               f"topic(s) of {self.setup.mapping.source} -> {self.setup.path}")

    def _on_message(self, topic: str, msg: Any) -> None:
        self.recording.feed(topic, msg, self.get_clock().now().nanoseconds * 1e-9)

    def _on_end_episode(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """An episode end now, as an episode-end message would say it (for a robot that signals none)."""
        counts = self.recording.assembler.counts
        before = (counts["episode_ends"], counts["episode_ends_unattached"])
        self.recording.assembler.end_episode(self.get_clock().now().nanoseconds * 1e-9)
        if counts["episode_ends_unattached"] > before[1]:
            response.success, response.message = False, "no step to end: the episode has ended already, or no step came"
        else:
            response.success = True
            response.message = ("the episode ends at the latest step" if counts["episode_ends"] > before[0]
                                else "the episode end waits for the messages before it (time: header)")
        return response

    def done(self) -> bool:
        return self.recording.full and self.params.values.exit_when_done

    def finish(self) -> None:
        """Finish the file and announce it (once; also on Ctrl-C)."""
        if self.summary is not None:
            return
        self.summary = self.recording.finish()
        counts = self.summary["recording"]
        dropped = ", ".join(f"{k} {v}" for k, v in counts["dropped"].items() if v) or "none"
        self.get_logger().info(f"finished {self.summary['path']}: {self.summary['transitions']} transitions, "
                               f"{counts['episodes']} episode(s), dropped steps: {dropped}")
        try:
            self._dataset_pub.publish(common.json_msg({"path": self.summary["path"],
                                                       "task": self.setup.spec.to_dict(),
                                                       "transitions": self.summary["transitions"]}))
        except Exception as exc:  # the context may be shut down already (Ctrl-C)
            self.get_logger().warning(f"could not announce {self.summary['path']}: {exc}")

    def _on_diagnostics(self) -> None:
        counts = self.recording.assembler.counts
        values = {"file": str(self.setup.path), "transitions": self.recording.written,
                  "steps": counts["steps"], "episodes": counts["episodes"], "gaps": counts["gaps"],
                  **{f"dropped_{k}": v for k, v in counts["dropped"].items()},
                  **{f"messages{t}": n for t, n in counts["messages"].items()},
                  **{f"bad_messages{t}": n for t, n in counts["bad_messages"].items()}}
        dropped = sum(counts["dropped"].values())
        level = 1 if dropped or any(counts["bad_messages"].values()) else 0
        self._diag_pub.publish(common.diagnostic_status(self, f"{self.recording.written} transitions recorded",
                                                        values, level))


def main(args: list[str] | None = None) -> int:
    """Init, record until SIGINT or max_transitions, finish the file; exit 1 on an invalid configuration."""
    return common.run_node("robot_recorder", RobotRecorderNode, (ConfigError,), 1, args=args,
                           keep_spinning=lambda node: not node.done(), before_destroy=RobotRecorderNode.finish)


if __name__ == "__main__":
    sys.exit(main())
