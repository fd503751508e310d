"""launch/continual.launch.py under `ros2 launch`, as a ROS user starts it: the test profile from a fresh
working directory (the profile's relative paths land there), every task recorded, learned and served (seen
from outside over the topics), then Ctrl-C to the terminal's process group: launch and every node exit 0
with no traceback and no escalation to SIGTERM. Again in a namespace with use_sim_time.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_tools import Command, requires_ros2, ros2, wait_for_nodes
from std_msgs.msg import Float64MultiArray, String

from cugro_ros.runs.topology import NODES

pytestmark = requires_ros2
LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TASKS = 2   # config/pipeline_test.yaml


class Observer:
    """Someone watching the pipeline from outside: the announcements (latched) and the served actions."""

    def __init__(self, context, namespace: str):
        import rclpy

        self.node = rclpy.create_node("launch_observer", context=context)
        self.datasets: list[dict] = []
        self.checkpoints: list[dict] = []
        self.active: list[dict] = []
        self.actions_after_last_active = 0
        ns = namespace
        self.node.create_subscription(String, f"{ns}/dataset", lambda m: self.datasets.append(json.loads(m.data)),
                                      LATCHED)
        self.node.create_subscription(String, f"{ns}/checkpoint",
                                      lambda m: self.checkpoints.append(json.loads(m.data)), LATCHED)
        self.node.create_subscription(String, f"{ns}/eval/policy/active", self._on_active, LATCHED)
        self.node.create_subscription(Float64MultiArray, f"{ns}/eval/action", self._on_action, 10)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def _on_active(self, msg) -> None:
        self.active.append(json.loads(msg.data))
        self.actions_after_last_active = 0

    def _on_action(self, msg) -> None:
        self.actions_after_last_active += 1

    def every_task_served(self) -> bool:
        return (len({d["path"] for d in self.datasets}) == TASKS
                and any(c["num_tasks"] == TASKS for c in self.checkpoints)
                and bool(self.active) and self.active[-1]["num_tasks"] == TASKS
                and self.actions_after_last_active >= 5)

    def state(self) -> str:
        return (f"datasets {len(self.datasets)}, checkpoints {[c['num_tasks'] for c in self.checkpoints]}, "
                f"policy serving {[a['num_tasks'] for a in self.active]}, "
                f"actions since {self.actions_after_last_active}")


@pytest.mark.parametrize("arguments,namespace", [
    ("profile:=test", ""),
    ("profile:=test namespace:=/robot1 use_sim_time:=true", "/robot1"),
], ids=["root", "namespace_sim_time"])
def test_launch_records_learns_serves_every_task_and_stops_on_ctrl_c(tmp_path, rclpy_context, arguments, namespace):
    cwd = tmp_path / "fresh"
    cwd.mkdir()
    launch = Command(f"ros2 launch cugro_ros continual.launch.py {arguments}", cwd=cwd, log=tmp_path / "launch.log")
    observer = Observer(rclpy_context, namespace)
    try:
        deadline = time.monotonic() + 180
        while not observer.every_task_served():
            assert launch.alive(), f"ros2 launch exited early:\n{launch.output()[-4000:]}"
            assert time.monotonic() < deadline, f"not every task served after 180 s ({observer.state()}):\n" \
                                                f"{launch.output()[-4000:]}"
            observer.executor.spin_once(timeout_sec=0.05)
        if namespace:   # use_sim_time reached every node but the simulators (the clocks)
            names = {node: f"{namespace}{'/' + node.namespace if node.namespace else ''}/{node.name}"
                     for node in NODES}
            wait_for_nodes(*names.values())
            # Three at a time: six `ros2 param get` processes at once beside the six nodes on 2 cores left one
            # that had printed its answer hanging in its own shutdown past 30 s (once, fresh-clone CI).
            with ThreadPoolExecutor(3) as pool:
                got = dict(zip(names, pool.map(lambda full: ros2("param", "get", full, "use_sim_time",
                                                                 timeout=60).stdout,
                                               names.values()), strict=True))
            for node, full in names.items():
                assert ("True" in got[node]) != node.publishes_clock, f"{full} use_sim_time: {got[node]}"
    except BaseException:
        launch.kill()
        raise
    finally:
        observer.executor.shutdown()
        observer.node.destroy_node()

    code, seconds, out = launch.stop(timeout=20)
    assert code == 0, f"ros2 launch exited {code} after Ctrl-C:\n{out[-4000:]}"
    assert "Traceback" not in out, out[-6000:]
    assert "escalating to 'SIGTERM'" not in out, out[-4000:]
    assert out.count("process has finished cleanly") == len(NODES), out[-4000:]
    assert seconds < 5.0, f"the launch took {seconds:.1f} s to stop"
    # the profile's relative paths, in the launch's working directory
    assert len(list((cwd / "runs" / "continual" / "datasets").glob("*.mcap"))) == TASKS
    assert sorted(p.name for p in (cwd / "runs" / "continual" / "checkpoints").glob("task_*")) == ["task_00",
                                                                                                   "task_01"]


def test_a_node_that_fails_at_start_up_stops_the_launch_loudly(tmp_path):
    """One node refuses its parameter file at start-up: the launch stops at once, saying which node and why,
    every other node (interrupted wherever its start-up was) exits 0 without a traceback, and `ros2 launch`
    exits 1, instead of a pipeline that runs on without its simulator and never learns."""
    import pathlib

    import yaml

    profile = yaml.safe_load((pathlib.Path(__file__).resolve().parents[1] / "config" / "pipeline_test.yaml")
                             .read_text())
    profile["simulator"]["ros__parameters"]["horizon"] = -1
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(profile))
    launch = Command(f"ros2 launch cugro_ros continual.launch.py params_file:={bad}", cwd=tmp_path,
                     log=tmp_path / "launch.log")
    code = launch.wait(60)
    out = launch.output()
    assert code == 1, f"ros2 launch exited {code}:\n{out[-4000:]}"
    assert "stopping the launch: simulator-" in out and "exited with code 1" in out, out[-4000:]
    assert "simulator: invalid configuration:" in out and "horizon" in out, out[-4000:]
    assert "Traceback" not in out, out[-6000:]
    assert out.count("process has finished cleanly") == len(NODES) - 1, out[-4000:]
