"""The robot_recorder node as a lab runs it beside its robot: someone's driver publishes JointState, commands,
rewards with rclpy's default QoS; the operator ends episodes with the `~/end_episode` service (the robot
publishes none); Ctrl-C finishes the file, `kill -9` leaves one `cugro dataset recover` finishes with every
flushed transition; the file holds exactly the transitions the driver's messages make."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from node_process import ROOT, NodeProcess, subprocess_env
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from cugro_ros.core.data import read_dataset

DEFAULT_QOS = 10
MAPPING = {"observation": [{"topic": "/arm/joint_states", "type": "sensor_msgs/msg/JointState",
                            "joints": ["wrist", "elbow"], "fields": ["position"]}],
           "max_age_s": 0.5,
           "action": {"topic": "/arm/commands", "type": "std_msgs/msg/Float64MultiArray", "size": 1},
           "reward": {"topic": "/arm/reward", "type": "std_msgs/msg/Float64"},
           "alignment": {"tolerance_s": 0.2, "max_gap_s": 2.0}}
ROBOT = {"family": {"name": "arm", "observation_size": 2, "action_low": [-1.0], "action_high": [1.0]},
         "tasks": [{"params": {}}]}


class Driver(Node):
    """The robot's driver and its operator's console: default-QoS publishers, a service client."""

    def __init__(self, context):
        super().__init__("arm_driver", context=context)
        self.joints = self.create_publisher(JointState, "/arm/joint_states", DEFAULT_QOS)
        self.commands = self.create_publisher(Float64MultiArray, "/arm/commands", DEFAULT_QOS)
        self.rewards = self.create_publisher(Float64, "/arm/reward", DEFAULT_QOS)
        self.end = self.create_client(Trigger, "/robot_recorder/end_episode")
        self.diag: dict[str, str] = {}
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, DEFAULT_QOS)
        self.spinner = SingleThreadedExecutor(context=context)
        self.spinner.add_node(self)
        self.k = 0

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            if s.name.endswith("robot_recorder"):
                self.diag = {kv.key: kv.value for kv in s.values}

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spinner.spin_once(timeout_sec=0.005)

    def step(self) -> None:
        """State k (joints in the driver's own order), command k, then reward k."""
        k = self.k
        msg = JointState()
        msg.name, msg.position = ["elbow", "wrist"], [float(-k), float(k)]
        self.joints.publish(msg)
        self.spin_for(0.01)
        self.commands.publish(Float64MultiArray(data=[0.01 * k]))
        self.spin_for(0.02)
        self.rewards.publish(Float64(data=float(10 * k)))
        self.spin_for(0.02)
        self.k += 1

    def call_end(self) -> Trigger.Response:
        future = self.end.call_async(Trigger.Request())
        deadline = time.monotonic() + 10
        while not future.done():
            assert time.monotonic() < deadline, "no answer from ~/end_episode"
            self.spinner.spin_once(timeout_sec=0.02)
        return future.result()


@pytest.fixture
def driver(rclpy_context):
    d = Driver(rclpy_context)
    yield d
    d.spinner.shutdown()
    d.destroy_node()


def _start(tmp_path) -> NodeProcess:
    (tmp_path / "arm_io.yaml").write_text(yaml.safe_dump(MAPPING))
    (tmp_path / "arm.yaml").write_text(yaml.safe_dump(ROBOT))
    return NodeProcess("robot_recorder", "-p", "io_mapping:=arm_io.yaml", "-p", "task_file:=arm.yaml",
                       "-p", "flush_period_s:=0.1", cwd=tmp_path, log=tmp_path / "robot_recorder.log")


def _wait_matched(driver: Driver, node: NodeProcess) -> None:
    """Until the recorder has received a state and a reward (neither makes a step): its readers have matched
    too, not only the driver's writers (discovery is not symmetric in time)."""
    deadline = time.monotonic() + 30
    warm_up = JointState(name=["wrist", "elbow"], position=[-1.0, 1.0])

    def received(topic: str) -> bool:
        return int(driver.diag.get(f"messages{topic}", 0)) > 0

    while not (received("/arm/joint_states") and received("/arm/reward") and driver.commands.get_subscription_count()
               and driver.end.service_is_ready()):
        assert node.alive(), node.output()[-3000:]
        assert time.monotonic() < deadline, "robot_recorder's endpoints never matched:\n" + node.output()[-2000:]
        driver.joints.publish(warm_up)
        driver.rewards.publish(Float64(data=-1.0))     # no step is open: ignored
        driver.spin_for(0.1)


def test_episodes_ended_by_the_service_and_ctrl_c_finishes_the_file(driver, tmp_path):
    node = _start(tmp_path)
    try:
        _wait_matched(driver, node)
        for _ in range(5):
            driver.step()
        assert driver.call_end().success
        assert not driver.call_end().success              # nothing left to end: refused, with the reason
        for _ in range(4):
            driver.step()
        driver.spin_for(0.3)
        node.stop_and_check_clean()
    finally:
        if node.alive():
            node.kill()
    data = read_dataset(next((tmp_path / "datasets").glob("*.mcap")))
    # 9 commands; the 5th is ended by the service; the last has no next step (end of data): 8 transitions
    np.testing.assert_array_equal(data.obs[:, 0], [0, 1, 2, 3, 4, 5, 6, 7])      # wrist first, as mapped
    np.testing.assert_array_equal(data.obs[:, 1], [0, -1, -2, -3, -4, -5, -6, -7])
    np.testing.assert_array_equal(data.actions[:, 0], 0.01 * np.arange(8))
    np.testing.assert_array_equal(data.rewards, 10.0 * np.arange(8))
    np.testing.assert_array_equal(data.episode, [0, 0, 0, 0, 0, 1, 1, 1])
    assert list(np.flatnonzero(data.truncated)) == [4, 7] and not data.terminated.any()
    np.testing.assert_array_equal(data.next_obs[:4, 0], [1, 2, 3, 4])
    assert "finished" in node.output() and "end_of_data 1" in node.output()


def test_kill_9_leaves_a_file_recover_finishes_with_every_flushed_transition(driver, tmp_path):
    node = _start(tmp_path)
    try:
        _wait_matched(driver, node)
        for _ in range(12):
            driver.step()
        driver.spin_for(0.5)                              # > flush_period_s: the chunk is on disk
    finally:
        node.kill()
    path = next((tmp_path / "datasets").glob("*.mcap"))
    out = subprocess.run([sys.executable, "-m", "cugro_ros.cli", "dataset", "recover", str(path)], cwd=tmp_path,
                         env=subprocess_env(PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    data = read_dataset(next((tmp_path / "datasets").glob("*.recovered.mcap")))
    # the 12th step waits for its next one, and the 11th to learn whether the episode goes on after it
    # (truncated or not); the 10 before them were written and flushed, and nothing else is lost
    assert len(data) == 10
    np.testing.assert_array_equal(data.obs[:, 0], np.arange(10))
    np.testing.assert_array_equal(data.rewards, 10.0 * np.arange(10))
