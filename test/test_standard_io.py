"""The policy node on a robot's standard topics (io_mapping): driven by someone's robot code with rclpy's
default QoS, it answers a JointState + Imu observation with a Twist command, and an input that is missing,
too old or malformed (a joint that is not there, a NaN) is refused, counted by reason and never acted on.
Start-up: a mapping that does not fit the checkpoint, or a missing file, stops the node with one line."""

from __future__ import annotations

import math
import subprocess
import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from node_process import ROOT, NodeProcess, subprocess_env
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from cugro_ros.core.data.dataset import Dataset
from cugro_ros.core.task_sequence import parse_task_sequence

DEFAULT_QOS = 10
MAPPING = {
    "observation": [
        {"topic": "/arm/joint_states", "type": "sensor_msgs/msg/JointState", "joints": ["wrist"],
         "fields": ["position"]},
        {"topic": "/arm/imu", "type": "sensor_msgs/msg/Imu", "fields": ["angular_velocity.z"]},
    ],
    "max_age_s": 1.0,
    "action": {"topic": "/arm/cmd_vel", "type": "geometry_msgs/msg/Twist", "fields": ["angular.z"]},
}
ROBOT = {"family": {"name": "arm", "observation_size": 2, "action_low": [-0.5], "action_high": [0.5]},
         "tasks": [{"params": {}}]}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A checkpoint of the robot family (2 observation values, 1 action in [-0.5, 0.5]) from random data."""
    import torch

    from cugro_ros.core.cugro.config import load_config
    from cugro_ros.runs.trainer import ContinualTrainer

    torch.set_num_threads(1)
    spec = parse_task_sequence(ROBOT, "arm.yaml")[0]
    rng = np.random.default_rng(0)
    n = 200
    obs = rng.normal(size=(n, 2))
    data = Dataset(spec=spec, obs=obs, actions=rng.uniform(-0.5, 0.5, (n, 1)), rewards=-np.abs(obs[:, 0]),
                   next_obs=obs + 0.1, terminated=np.zeros(n, bool), truncated=np.arange(n) % 50 == 49,
                   episode=np.arange(n) // 50, step=np.arange(n) % 50, behavior_return=-20.0, random_return=-40.0)
    out = tmp_path_factory.mktemp("arm") / "run"
    overrides = {"state.steps": 20, "behavior.epochs": None, "behavior.steps": 20, "critic.steps": 20}
    ContinualTrainer(load_config("test", overrides), "cugro", out, final=True).run([data])
    return out


class Robot(Node):
    """Someone's robot code: default-QoS publishers of its state, a default-QoS subscriber of its command."""

    def __init__(self, context):
        super().__init__("arm_driver", context=context)
        self.joints = self.create_publisher(JointState, "/arm/joint_states", DEFAULT_QOS)
        self.imu = self.create_publisher(Imu, "/arm/imu", DEFAULT_QOS)
        self.commands: list[Twist] = []
        self.diag: list[dict] = []
        self.create_subscription(Twist, "/arm/cmd_vel", self.commands.append, DEFAULT_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, DEFAULT_QOS)
        self.spinner = SingleThreadedExecutor(context=context)
        self.spinner.add_node(self)

    def _on_diag(self, msg) -> None:
        self.diag += [{kv.key: kv.value for kv in s.values} for s in msg.status if s.name.endswith("policy")]

    def state(self, names=("wrist",), position=(0.3,)) -> None:
        msg = JointState()
        msg.name, msg.position = list(names), [float(p) for p in position]
        self.joints.publish(msg)

    def turn(self, z: float = 0.1) -> None:
        msg = Imu()
        msg.angular_velocity.z = z
        self.imu.publish(msg)

    def spin_until(self, condition, what: str, policy: NodeProcess, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert policy.alive(), f"policy exited:\n{policy.output()[-3000:]}"
            assert time.monotonic() < deadline, f"timed out waiting for {what}:\n{policy.output()[-2000:]}"
            self.spinner.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spinner.spin_once(timeout_sec=0.02)

    def rejected(self, reason: str) -> int:
        return int(self.diag[-1][f"rejected_{reason}"]) if self.diag else 0


def _write(tmp_path, mapping=MAPPING) -> None:
    (tmp_path / "arm_io.yaml").write_text(yaml.safe_dump(mapping))
    (tmp_path / "arm.yaml").write_text(yaml.safe_dump(ROBOT))


def test_the_policy_serves_a_robots_standard_topics_and_refuses_bad_or_stale_inputs(
        checkpoint, rclpy_context, tmp_path):
    _write(tmp_path)
    policy = NodeProcess("policy", "-p", "io_mapping:=arm_io.yaml", "-p", f"checkpoint:={checkpoint}",
                         "-p", "task_index:=0", "-p", "diagnostics_period_s:=0.2", cwd=tmp_path,
                         log=tmp_path / "policy.log")
    robot = Robot(rclpy_context)
    try:
        robot.spin_until(lambda: robot.joints.get_subscription_count() and robot.imu.get_subscription_count()
                         and robot.count_publishers("/arm/cmd_vel") and robot.diag, "the policy's endpoints", policy)
        # the Imu never came: missing, no command (sent again until the count shows it: discovery may lag)
        robot.spin_until(lambda: robot.state() or robot.spin_for(0.1) or robot.rejected("missing_input") > 0,
                         "a missing input counted", policy)
        assert robot.commands == []

        def answered() -> bool:
            robot.turn()
            robot.spin_for(0.05)
            robot.state()
            robot.spin_for(0.1)
            return bool(robot.commands)

        robot.spin_until(answered, "a command for a complete observation", policy)
        command = robot.commands[-1]
        assert math.isfinite(command.angular.z) and -0.5 <= command.angular.z <= 0.5
        assert (command.linear.x, command.linear.y, command.angular.x) == (0.0, 0.0, 0.0)

        robot.spin_for(1.3)                 # the Imu is older than max_age_s now
        answered_before = len(robot.commands)
        robot.state()
        robot.spin_until(lambda: robot.rejected("stale_input") > 0, "a stale input counted", policy)
        robot.turn()                        # fresh again; then a joint state without the joint, and a NaN
        robot.state(names=("elbow",), position=(0.3,))
        robot.state(position=(float("nan"),))
        robot.spin_until(lambda: robot.rejected("bad_input") >= 2, "two bad inputs counted", policy)
        robot.spin_for(0.3)
        assert len(robot.commands) == answered_before      # none of them was acted on
        robot.spin_until(answered, "a command once the inputs are good again", policy)
        assert all(math.isfinite(c.angular.z) for c in robot.commands)
        policy.stop_and_check_clean()
    finally:
        robot.spinner.shutdown()
        robot.destroy_node()
        if policy.alive():
            policy.kill()


@pytest.mark.parametrize(("mapping", "expected"), [
    ({**MAPPING, "action": {"topic": "/arm/cmd", "type": "std_msgs/msg/Float64MultiArray", "size": 2}},
     "takes 2 observation and 1 action values; io_mapping arm_io.yaml gives 2 and 2"),
    (None, "io_mapping: mapping file 'arm_io.yaml' not found"),
    ({**MAPPING, "max_agee_s": 1.0}, "max_agee_s"),
])
def test_a_mapping_that_does_not_fit_stops_the_start_with_one_line(checkpoint, tmp_path, mapping, expected):
    _write(tmp_path, mapping or {})
    if mapping is None:
        (tmp_path / "arm_io.yaml").unlink()
    out = subprocess.run(
        f". {ROOT}/install/local_setup.bash && {ROOT}/install/cugro_ros/lib/cugro_ros/policy --ros-args "
        f"-p io_mapping:=arm_io.yaml -p checkpoint:={checkpoint} -p task_index:=0",
        shell=True, executable="/bin/bash", cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True,
        timeout=60)
    assert out.returncode == 1, out.stdout + out.stderr
    assert expected in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert len([line for line in out.stderr.splitlines() if line.startswith("policy:")]) == 1, out.stderr
