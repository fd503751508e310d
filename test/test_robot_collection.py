"""The collector on a robot (`io_mapping`): its SAC agent drives the stand-in robot (examples/, plain rclpy,
default QoS) through /joint_states and a forward controller's commands, learns from the transitions the
robot's own topics make (reward, episode end), and saves a dataset of exactly `steps_per_task` of them."""

from __future__ import annotations

import json
import math

import numpy as np
import yaml
from node_process import ROOT, NodeProcess
from ros_tools import Command

from cugro_ros.core.data import read_dataset

MAPPING = {"observation": [{"topic": "/joint_states", "type": "sensor_msgs/msg/JointState",
                            "joints": ["pendulum_joint"], "fields": ["position", "velocity"]}],
           "max_age_s": 0.2,
           "action": {"topic": "/pendulum_controller/commands", "type": "std_msgs/msg/Float64MultiArray", "size": 1},
           "reward": {"topic": "/reward", "type": "std_msgs/msg/Float64"},
           "episode_end": {"topic": "/episode_end", "kind": "truncated"},
           "alignment": {"tolerance_s": 0.06}}
ROBOT = {"family": {"name": "stand_in_pendulum", "observation_size": 2, "action_low": [-2.0], "action_high": [2.0]},
         "tasks": [{"params": {}}]}


def test_the_collector_learns_on_a_robots_own_topics(tmp_path):
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(MAPPING))
    (tmp_path / "my_robot.yaml").write_text(yaml.safe_dump(ROBOT))
    robot = Command(f"python {ROOT}/examples/stand_in_robot.py --rate 25 --horizon 40", cwd=tmp_path,
                    log=tmp_path / "robot.log")
    collector = NodeProcess("collector", "-p", "io_mapping:=robot.yaml", "-p", "task_file:=my_robot.yaml",
                            "-p", "profile:=test", "-p", "steps_per_task:=120", "-p", "warmup_steps:=40",
                            "-p", "output_dir:=datasets", "-p", "exit_when_done:=true", cwd=tmp_path,
                            log=tmp_path / "collector.log")
    try:
        code = collector.wait(timeout=120)
        assert code == 0, collector.output()[-3000:]
    finally:
        if collector.alive():
            collector.kill()
        code, _, robot_out = robot.stop(timeout=15)
    assert "Traceback" not in collector.output() + robot_out, collector.output()[-2000:] + robot_out
    data = read_dataset(next((tmp_path / "datasets").glob("*.mcap")))
    assert len(data) == 120 and data.obs.shape == (120, 2) and data.spec.family == "stand_in_pendulum"
    assert np.all(np.abs(data.actions) <= 2.0) and data.truncated.sum() >= 2 and not data.terminated.any()
    assert math.isfinite(data.behavior_return) and math.isnan(data.random_return)
    counts = json.loads(next(x for x in robot_out.splitlines() if x.startswith("stand_in_robot: "))
                        .split(": ", 1)[1].replace("'", '"'))
    assert counts["steps"] >= 120 and counts["bad_commands"] == 0        # the robot moved under the agent
    # each transition's next observation is the state the robot reached: the next one's observation
    cont = ~(data.truncated[:-1] | data.terminated[:-1])
    np.testing.assert_array_equal(data.next_obs[:-1][cont], data.obs[1:][cont])
