"""A robot's standard topics as the suite's observation and action vectors, per a mapping file.

The mapping (docs/mapping.md, read by core/bridge/mapping.py) names the observation sources
(JointState, Odometry, Imu, Twist, Float64MultiArray topics and their fields) and the action sink
(a ros2_control forward controller's Float64MultiArray, a Twist or a JointState command). Every
source is subscribed once with `CONTROL_QOS` (reliable, volatile: what a default-QoS publisher
offers; `qos_overrides.<topic>.subscription.reliability:=best_effort` for a sensor-data driver).

A decision is due when a message of the first source arrives (it paces the controller, as a
simulator's `observation` does); it is taken only if every source's newest message is fresh
(`max_age_s`), else it is refused and counted by reason, and no command is sent.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Bool, Float32, Float64, Float64MultiArray

from cugro_ros.core.bridge.assembler import ObservationAssembler, StaleObservation
from cugro_ros.core.bridge.fields import FieldError, fill_action
from cugro_ros.core.bridge.mapping import IOMapping
from cugro_ros.core.profiles import ConfigError
from cugro_ros.ros import common

# Why a decision due was not taken (counted per reason, reported on /diagnostics).
INPUT_REJECT_REASONS = ("bad_input", "missing_input", "stale_input")


# Every type a mapping may name (core/bridge/mapping.py checks the names; this is their rclpy class).
MESSAGE_CLASSES = {f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}": cls
                   for cls in (JointState, Odometry, Imu, Twist, Float64MultiArray, Float64, Float32, Bool)}


def message_class(type_name: str, where: str) -> Any:
    if type_name not in MESSAGE_CLASSES:
        raise ConfigError(f"{where}: message type '{type_name}' has no rclpy class here; known: "
                          f"{sorted(MESSAGE_CLASSES)}")
    return MESSAGE_CLASSES[type_name]


class StandardIO:
    """Subscribes to the mapping's sources and publishes its command; `on_observation(obs, start)` is called
    with the assembled vector when a decision is due and every input is fresh. Refusals are counted in
    `rejected` (the node's own counter, so that its diagnostics report them beside its other reasons)."""

    def __init__(self, node: Node, mapping: IOMapping, on_observation: Callable[[np.ndarray, float], None],
                 rejected: Counter[str], on_message: Callable[[str, Any, float], None] | None = None):
        self.node = node
        self.mapping = mapping
        self.assembler = ObservationAssembler(mapping)
        self.rejected = rejected
        for reason in INPUT_REJECT_REASONS:
            rejected.setdefault(reason, 0)
        self._on_observation = on_observation
        self._on_message_seen = on_message      # every source message too (a collector learns from them)
        self._trigger = mapping.observation[0].topic
        types: dict[str, str] = {}
        for source in mapping.observation:
            types.setdefault(source.topic, source.type)
        for topic, type_name in types.items():
            node.create_subscription(message_class(type_name, f"{mapping.source}: {topic}"), topic,
                                     partial(self._on_message, topic), common.CONTROL_QOS,
                                     qos_overriding_options=QoSOverridingOptions.with_default_policies())
        sink = mapping.action
        self._command_type = message_class(sink.type, f"{mapping.source}: action {sink.topic}")
        self._publisher = node.create_publisher(self._command_type, sink.topic, common.CONTROL_QOS)

    @property
    def observation_size(self) -> int:
        return self.mapping.observation_size

    @property
    def action_size(self) -> int:
        return self.mapping.action_size

    def describe(self) -> str:
        sources = ", ".join(f"{s.topic} ({s.type.rsplit('/', 1)[-1]})" for s in self.mapping.observation)
        sink = self.mapping.action
        return f"observation from {sources}; commands on {sink.topic} ({sink.type.rsplit('/', 1)[-1]})"

    def subscribe_others(self, callback: Callable[[str, Any, float], None]) -> None:
        """Also subscribe to the mapping's action, reward and episode-end topics (what transitions are made of:
        the command as the robot receives it), each message given to `callback(topic, msg, receipt time)`."""
        sources = {s.topic for s in self.mapping.observation}
        for topic, type_name in self.mapping.topics():
            if topic not in sources:
                self.node.create_subscription(message_class(type_name, f"{self.mapping.source}: {topic}"), topic,
                                              lambda msg, t=topic: callback(t, msg, self._now_s()),
                                              common.CONTROL_QOS)

    def _now_s(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _on_message(self, topic: str, msg: Any) -> None:
        start = time.perf_counter()
        now = self._now_s()
        if self._on_message_seen is not None:
            self._on_message_seen(topic, msg, now)
        try:
            self.assembler.update(topic, msg, now)   # the receipt time; `time: header` uses the stamp
        except FieldError as exc:
            self.rejected["bad_input"] += 1
            self.node.get_logger().warning(f"input refused on {topic}: {exc}", throttle_duration_sec=1.0)
            return
        if topic != self._trigger:
            return
        try:
            obs = self.assembler.observation(self._now_s())
        except StaleObservation as exc:
            self.rejected[f"{exc.reason}_input"] += 1
            self.node.get_logger().warning(f"no decision: {exc}", throttle_duration_sec=1.0)
            return
        self._on_observation(obs, start)

    def publish(self, action: np.ndarray) -> None:
        """`action` (finite, checked by the caller) as the mapping's command message."""
        msg = self._command_type()
        fill_action(self.mapping.action, msg, action)
        self._publisher.publish(msg)
