"""The collector node over real rclpy/Fast DDS against the real simulator node: it learns from exactly
the stream the simulator published, equals `cugro collect` for the same seed, survives bad input,
validates its parameters, and the colcon-installed executables run a sequence end to end."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from helpers import spin_until
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.tasks import TaskSpec, reference_tasks
from cugro_ros.core.transition import TransitionLayout
from cugro_ros.ros import common
from cugro_ros.ros.nodes.collector import CollectorNode
from cugro_ros.ros.nodes.simulator import SimulatorNode
from cugro_ros.runs.collect import collect_task, load_dataset, load_profile
from cugro_ros.runs.lockstep_collection import LockstepCollection

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL_LIB = ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros"
SEED, HORIZON, STEPS, WARMUP = 5, 40, 120, 40
KEEP_ALL_LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Listener(Node):
    """Records what the simulator publishes and what the collector reports."""

    def __init__(self, context):
        super().__init__("listener", context=context)
        self.transitions: list[np.ndarray] = []
        self.done: list[dict] = []
        self.diagnostics: list[dict[str, str]] = []
        self.layout: TransitionLayout | None = None
        self.create_subscription(Float64MultiArray, common.TRANSITION_TOPIC, self._on_transition, common.STREAM_QOS)
        self.create_subscription(String, "collector/done", lambda m: self.done.append(json.loads(m.data)),
                                 KEEP_ALL_LATCHED)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_transition(self, msg):
        self.layout, vector = common.parse_transition(msg)
        self.transitions.append(vector)

    def _on_diag(self, msg):
        for status in msg.status:
            if status.hardware_id == "collector":
                self.diagnostics.append({kv.key: kv.value for kv in status.values} | {"_message": status.message})


def _collector(context, **params) -> CollectorNode:
    defaults = {"profile": "test", "steps_per_task": STEPS, "warmup_steps": WARMUP, "seed": SEED,
                "log_period_s": 60.0}
    overrides = [Parameter(k, value=v) for k, v in {**defaults, **params}.items()]
    return CollectorNode(context=context, parameter_overrides=overrides)


def test_collector_learns_the_simulator_stream_and_matches_in_process(rclpy_context, tmp_path):
    sim = SimulatorNode(context=rclpy_context, parameter_overrides=[
        Parameter("family", value="halfcheetah_vel"), Parameter("num_tasks", value=2),
        Parameter("horizon", value=HORIZON), Parameter("seed", value=SEED), Parameter("switch_settle_s", value=0.05)])
    collector = _collector(rclpy_context, output_dir=str(tmp_path), exit_when_done=True, diagnostics_period_s=0.1)
    listener = Listener(rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    for node in (sim, collector, listener):
        executor.add_node(node)
    try:
        spin_until(executor, lambda: collector.finished, "the collector to finish both tasks", 30.0)
        spin_until(executor, lambda: len(listener.done) == 2, "two ~/done reports", 5.0)
        # A report from between the two tasks may also say "done": wait for the one after both.
        spin_until(executor, lambda: any(d["state"] == "done" and d["tasks_done"] == "2"
                                          for d in listener.diagnostics),
                   "a diagnostics report of the finished collector", 5.0)
    finally:
        executor.shutdown()
        for node in (sim, collector, listener):
            node.destroy_node()

    assert len(listener.transitions) == 2 * STEPS  # the simulator stepped only for the collector
    published = listener.layout.unpack(np.array(listener.transitions))
    config = load_profile("test").replace(steps=STEPS, warmup_steps=WARMUP)
    for k, spec in enumerate(reference_tasks("halfcheetah_vel", 2, horizon=HORIZON)):
        report = listener.done[k]
        assert TaskSpec.from_dict(report["task"]) == spec and report["foreign_transitions"] == 0
        data = load_dataset(report["path"])
        rows = slice(k * STEPS, (k + 1) * STEPS)
        # What the collector learned from is exactly what the simulator published...
        np.testing.assert_array_equal(data.obs, published["obs"][rows])
        np.testing.assert_array_equal(data.actions, published["action"][rows])
        np.testing.assert_array_equal(data.rewards, published["reward"][rows])
        np.testing.assert_array_equal(data.next_obs, published["next_obs"][rows])
        np.testing.assert_array_equal(data.truncated, published["truncated"][rows].astype(bool))
        np.testing.assert_array_equal(data.episode, published["episode"][rows].astype(int))
        assert data.metadata["source"] == "collector node" and data.metadata["updates"] == STEPS - WARMUP + 1
        # ... and equals the in-process collector with the same seed, action for action.
        direct = collect_task(spec, config, seed=SEED)
        np.testing.assert_array_equal(data.actions, direct.actions)
        np.testing.assert_array_equal(data.obs, direct.obs)
        assert data.behavior_return == direct.behavior_return and data.random_return == direct.random_return
    assert sim.get_parameter("task_index").value == 1
    last = [d for d in listener.diagnostics if d["state"] == "done"][-1]
    assert last["tasks_done"] == "2" and last["steps"] == str(STEPS) and last["bad_transitions"] == "0"
    assert float(last["last_episode_return"]) < 0  # halfcheetah_vel rewards are never positive


class FakeSimulator(Node):
    def __init__(self, context, listen: bool = True):
        super().__init__("fake_simulator", context=context)
        self.actions: list[np.ndarray] = []
        self.task_pub = self.create_publisher(String, common.TASK_TOPIC, common.LATCHED_QOS)
        self.obs_pub = self.create_publisher(Float64MultiArray, common.OBS_TOPIC, common.OBSERVATION_QOS)
        self.tr_pub = self.create_publisher(Float64MultiArray, common.TRANSITION_TOPIC, common.STREAM_QOS)
        if listen:
            self.listen()

    def listen(self) -> None:
        self.create_subscription(Float64MultiArray, common.ACTION_TOPIC,
                                 lambda m: self.actions.append(np.array(m.data)), common.CONTROL_QOS)


@pytest.fixture
def against_fake(rclpy_context):
    """A collector (test profile) beside a fake simulator, on one executor; destroyed afterwards."""
    collector = _collector(rclpy_context)
    fake = FakeSimulator(rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(collector)
    executor.add_node(fake)
    yield collector, fake, executor
    executor.shutdown()
    collector.destroy_node()
    fake.destroy_node()


def test_bad_input_is_counted_and_the_node_keeps_acting(against_fake):
    collector, fake, executor = against_fake
    spec = reference_tasks("halfcheetah_vel", 1, horizon=HORIZON)[0]
    fake.task_pub.publish(String(data='{"family": "nope", "index": 0}'))
    spin_until(executor, lambda: collector.collection.counts["bad_tasks"] == 1, "the bad task to be counted", 5.0)
    fake.task_pub.publish(common.task_msg(spec))
    spin_until(executor, lambda: collector.collection.state == LockstepCollection.COLLECTING, "the task to start", 5.0)
    spin_until(executor, lambda: fake.obs_pub.get_subscription_count() > 0
               and fake.tr_pub.get_subscription_count() > 0, "subscriptions", 5.0)
    fake.obs_pub.publish(common.array_msg(np.zeros(3)))  # HalfCheetah observations have 17 values
    spin_until(executor, lambda: collector.collection.counts["bad_observations"] == 1, "the bad observation", 5.0)
    fake.tr_pub.publish(common.array_msg(np.zeros(40), [("seq", 1, 0)]))  # wrong layout labels
    spin_until(executor, lambda: collector.collection.counts["bad_transitions"] == 1, "the bad transition", 5.0)
    assert fake.actions == []
    fake.obs_pub.publish(common.array_msg(np.zeros(17)))
    spin_until(executor, lambda: len(fake.actions) == 1, "an action", 5.0)
    assert fake.actions[0].shape == (6,) and np.all(np.abs(fake.actions[0]) <= 1.0)
    # A second observation before the transition of the first action is held, not answered.
    fake.obs_pub.publish(common.array_msg(np.ones(17)))
    executor.spin_once(timeout_sec=0.2)
    assert len(fake.actions) == 1
    layout = TransitionLayout(17, 6)
    vector = layout.pack(seq=0, episode=0, step=0, obs=np.zeros(17), action=fake.actions[0], reward=1.0,
                         next_obs=np.ones(17), terminated=False, truncated=False)
    fake.tr_pub.publish(common.transition_msg(layout, vector))
    spin_until(executor, lambda: len(fake.actions) == 2, "the held observation to be answered", 5.0)
    assert collector.collection.task_run.loop.steps == 1 and collector.collection.task_run.foreign == 0


def test_hostile_numbers_are_refused_and_a_restarted_task_does_not_stall(against_fake):
    """Values a default-QoS client could send on `observation` / `transition` (NaN, float32 overflow, a
    NaN counter) are counted and never crash or stall the node; a bad answer to its action, or the
    simulator restarting the task (the same spec again), frees the loop for the next observation."""
    collector, fake, executor = against_fake
    spec = reference_tasks("halfcheetah_vel", 1, horizon=HORIZON)[0]
    layout = TransitionLayout(17, 6)

    def transition(action, **changes):
        fields = dict(seq=0, episode=0, step=0, obs=np.zeros(17), action=action, reward=1.0, next_obs=np.ones(17),
                      terminated=False, truncated=False) | changes
        return common.transition_msg(layout, layout.pack(**fields))

    fake.task_pub.publish(common.task_msg(spec))
    spin_until(executor, lambda: collector.collection.state == LockstepCollection.COLLECTING, "the task to start", 5.0)
    spin_until(executor, lambda: fake.obs_pub.get_subscription_count() > 0
               and fake.tr_pub.get_subscription_count() > 0 and fake.count_subscribers("action") > 0,
               "subscriptions", 5.0)
    for hostile in (np.full(17, 3.5e38), np.full(17, -1e300), np.full(17, np.nan)):
        fake.obs_pub.publish(common.array_msg(hostile))
    spin_until(executor, lambda: collector.collection.counts["bad_observations"] == 3, "the hostile observations", 5.0)
    assert fake.actions == []
    fake.obs_pub.publish(common.array_msg(np.zeros(17)))
    spin_until(executor, lambda: len(fake.actions) == 1, "an action", 5.0)
    fake.obs_pub.publish(common.array_msg(np.ones(17)))         # the next observation, held until the transition
    for bad in ({"seq": float("nan")}, {"reward": float("nan")}, {"obs": np.full(17, 3.5e38)},
                {"terminated": 0.5}):
        fake.tr_pub.publish(transition(fake.actions[0], **bad))
    spin_until(executor, lambda: collector.collection.counts["bad_transitions"] == 4, "the hostile transitions", 5.0)
    # The first bad answer freed the loop: the held observation was answered, nothing was learned.
    spin_until(executor, lambda: len(fake.actions) == 2, "the held observation answered", 5.0)
    assert collector.collection.task_run.loop.steps == 0 and all(np.all(np.isfinite(a)) for a in fake.actions)
    # The simulator restarts the task (same spec again) before answering: its in-flight action was
    # dropped, so the restart's first observation must be answered, not held.
    fake.task_pub.publish(common.task_msg(spec))
    spin_until(executor, lambda: collector.collection.counts["task_restarts"] == 1, "the restart", 5.0)
    fake.obs_pub.publish(common.array_msg(np.zeros(17)))
    spin_until(executor, lambda: len(fake.actions) == 3, "the restart's first observation answered", 5.0)


def test_an_action_waits_until_the_action_topic_is_matched(rclpy_context):
    collector = _collector(rclpy_context)
    fake = FakeSimulator(rclpy_context, listen=False)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(collector)
    executor.add_node(fake)
    try:
        fake.task_pub.publish(common.task_msg(reference_tasks("halfcheetah_vel", 1)[0]))
        spin_until(executor, lambda: collector.collection.state == LockstepCollection.COLLECTING, "the task to start",
                   5.0)
        spin_until(executor, lambda: fake.obs_pub.get_subscription_count() > 0, "the observation reader", 5.0)
        fake.obs_pub.publish(common.array_msg(np.zeros(17)))
        spin_until(executor, lambda: collector._unsent_action is not None, "the action to be held", 5.0)
        fake.listen()  # the simulator's action subscription appears late
        spin_until(executor, lambda: len(fake.actions) == 1, "the held action to be sent once matched", 5.0)
        np.testing.assert_array_equal(fake.actions[0], collector.collection.task_run.awaiting)
    finally:
        executor.shutdown()
        collector.destroy_node()
        fake.destroy_node()


def test_parameters_are_validated(rclpy_context):
    collector = _collector(rclpy_context)
    try:
        refused = collector.set_parameters([Parameter("agent", value="a2c")])[0]
        assert not refused.successful and "agent" in refused.reason
        refused = collector.set_parameters([Parameter("profile", value="nope")])[0]
        assert not refused.successful and "unknown collection profile 'nope'" in refused.reason
        assert collector.set_parameters([Parameter("steps_per_task", value=77)])[0].successful
        assert collector._config.steps == 77 and collector._config.name == "test"
    finally:
        collector.destroy_node()


def _ros2_run(executable: str, *args: str) -> list[str]:
    """What `ros2 run cugro_ros <executable>` does: source the colcon install, exec the executable."""
    command = " ".join([f". {ROOT / 'install' / 'local_setup.bash'} && exec {INSTALL_LIB / executable}", *args])
    return ["bash", "-c", command]


def _subprocess_env() -> dict[str, str]:
    env = dict(os.environ)  # ROS_DOMAIN_ID / discovery range from conftest
    venv = pathlib.Path(sys.executable).resolve().parents[1]
    env["AMENT_PREFIX_PATH"] = f"{ROOT / 'install' / 'cugro_ros'}:{venv}"
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.mark.skipif(not (INSTALL_LIB / "collector").exists(), reason="run scripts/setup.sh (colcon build) first")
def test_installed_executables_collect_a_sequence(tmp_path):
    env = _subprocess_env()
    seed = f"-p seed:={SEED}"
    sim = subprocess.Popen(_ros2_run("simulator", "--ros-args", seed, "-p family:=hopper_vel", "-p num_tasks:=2",
                                     f"-p horizon:={HORIZON}", "-p switch_settle_s:=0.05"),
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        done = subprocess.run(_ros2_run("collector", "--ros-args", seed, "-p profile:=test", "-p steps_per_task:=60",
                                        "-p warmup_steps:=20", f"-p output_dir:={tmp_path}", "-p exit_when_done:=true"),
                              env=env, capture_output=True, text=True, timeout=60)
    finally:
        sim.send_signal(signal.SIGINT)  # Ctrl-C, as after `ros2 run`; its clean exit is test_simulator_node's
        _, sim_err = sim.communicate(timeout=10)
    assert done.returncode == 0, done.stderr[-2000:] + "\nsimulator:\n" + sim_err[-2000:]
    assert "collection finished: the simulator has no next task" in done.stderr, done.stderr[-2000:]
    files = sorted(tmp_path.glob("*.mcap"))
    assert [f.name for f in files] == ["task000_hopper_vel.mcap", "task001_hopper_vel.mcap"]
    data = load_dataset(files[1])
    assert len(data) == 60 and data.metadata["agent"] == "sac" and data.spec.params == {"goal_velocity": 0.3}


@pytest.mark.skipif(not (INSTALL_LIB / "collector").exists(), reason="run scripts/setup.sh (colcon build) first")
def test_cugro_collect_over_ros_equals_in_process(tmp_path):
    args = ["collect", "--family", "swimmer_dir", "--tasks", "1", "--profile", "test", "--steps", "50",
            "--warmup-steps", "20", "--horizon", "25", "--seed", "2"]
    assert cugro_main([*args, "--transport", "ros", "--out", str(tmp_path / "ros")]) == 0
    assert cugro_main([*args, "--out", str(tmp_path / "inprocess")]) == 0
    over_ros = load_dataset(tmp_path / "ros" / "task000_swimmer_dir.mcap")
    direct = load_dataset(tmp_path / "inprocess" / "task000_swimmer_dir.mcap")
    assert over_ros.metadata["source"] == "collector node" and direct.metadata["source"] == "cugro collect"
    np.testing.assert_array_equal(over_ros.actions, direct.actions)
    np.testing.assert_array_equal(over_ros.next_obs, direct.next_obs)
    assert over_ros.behavior_return == direct.behavior_return
