"""The simulator node over real rclpy/Fast DDS: lockstep equals an in-process rollout, bad input is
counted, realtime holds and counts, parameters are validated, and the colcon-installed executable
starts and stops cleanly."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from helpers import NodeHarness
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from cugro_ros.core.profiles import ConfigError
from cugro_ros.core.simulation import TaskSimulator
from cugro_ros.core.tasks import TaskSpec, reference_tasks
from cugro_ros.ros import common
from cugro_ros.ros.nodes.simulator import SimulatorNode

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALLED = ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros" / "simulator"
HORIZON = 5
TASK_LOG_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SEED = 7


class Driver(Node):
    """The other side of the simulator: records everything it publishes, sends actions on request."""

    def __init__(self, context, name: str = "driver"):
        super().__init__(name, context=context)
        self.events: list[tuple[str, object]] = []  # arrival order across topics
        self.obs: list[np.ndarray] = []
        self.transitions: list[np.ndarray] = []
        self.tasks: list[TaskSpec] = []
        self.episodes: list[list[float]] = []
        self.clock_ns: list[int] = []
        self.diagnostics: list[dict[str, str]] = []
        self.create_subscription(Float64MultiArray, common.OBS_TOPIC, self._on_obs, common.OBSERVATION_QOS)
        self.create_subscription(Float64MultiArray, common.TRANSITION_TOPIC, self._on_transition, common.STREAM_QOS)
        # Latched, with a queue deep enough to keep every announcement (as a recorder would).
        self.create_subscription(String, common.TASK_TOPIC, self._on_task, TASK_LOG_QOS)
        self.create_subscription(Float64MultiArray, common.EPISODE_TOPIC,
                                 lambda m: self.episodes.append(list(m.data)), common.STREAM_QOS)
        self.create_subscription(Clock, "/clock", lambda m: self.clock_ns.append(
            m.clock.sec * 1_000_000_000 + m.clock.nanosec), common.CLOCK_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.action_pub = self.create_publisher(Float64MultiArray, common.ACTION_TOPIC, common.CONTROL_QOS)

    def _on_obs(self, msg):
        self.obs.append(np.array(msg.data))
        self.events.append(("obs", len(self.obs) - 1))

    def _on_transition(self, msg):
        layout, vector = common.parse_transition(msg)
        self.transitions.append(vector)
        self.events.append(("transition", len(self.transitions) - 1))

    def _on_task(self, msg):
        self.tasks.append(TaskSpec.from_json(msg.data))
        self.events.append(("task", len(self.tasks) - 1))

    def _on_diag(self, msg):
        for status in msg.status:
            if status.hardware_id == "simulator":
                self.diagnostics.append({kv.key: kv.value for kv in status.values} | {"_message": status.message})

    def act(self, action) -> None:
        self.action_pub.publish(common.array_msg(np.asarray(action, dtype=np.float64)))


class Harness(NodeHarness):
    def __init__(self, context, **params):
        self.context = context
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.sim = SimulatorNode(context=context, parameter_overrides=overrides)
        self.driver = Driver(context)
        super().__init__(context, self.sim, self.driver)

    def wait_matched(self) -> None:
        self.spin_until(lambda: self.driver.action_pub.get_subscription_count() > 0, what="action subscription")

    def drive_lockstep(self, actions: np.ndarray, after_obs: int = 0) -> None:
        """Wait for observation number `after_obs`, then answer each observation with the next action."""
        self.wait_matched()
        d = self.driver
        self.spin_until(lambda: len(d.obs) > after_obs, what=f"observation {after_obs}")
        start_tr = len(d.transitions)
        for i, action in enumerate(actions):
            d.act(action)
            self.spin_until(lambda i=i: len(d.transitions) > start_tr + i, what=f"transition {start_tr + i}")
        self.spin_until(lambda: len(d.obs) > after_obs + len(actions), what="the observation after the last step")

    def call(self, srv_type, name: str, request):
        client = self.driver.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=5.0), f"service {name} not available"
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=5.0)
        assert future.done(), f"service {name} did not answer"
        return future.result()

    def latest_diagnostics(self, **expect) -> dict[str, str]:
        """Wait for a report whose values include `expect` (as strings)."""
        def ok():
            return self.driver.diagnostics and all(self.driver.diagnostics[-1].get(k) == str(v)
                                                   for k, v in expect.items())
        self.spin_until(ok, timeout=5.0, what=f"diagnostics with {expect}")
        return self.driver.diagnostics[-1]



@pytest.fixture
def harness(rclpy_context):
    made = []

    def make(**params):
        h = Harness(rclpy_context, **params)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def expected_rollout(spec: TaskSpec, seed: int, actions: np.ndarray):
    sim = TaskSimulator(spec, seed=seed)
    observations, vectors, episodes = [sim.obs.copy()], [], []
    for a in actions:
        t = sim.step(a)
        vectors.append(sim.pack(t))
        observations.append(sim.obs.copy())
        if t.done:
            episodes.append([t.episode, t.episode_return, t.step + 1])
    sim.close()
    return observations, vectors, episodes


def test_lockstep_stream_equals_in_process_rollout_across_episodes_and_a_task_switch(harness):
    h = harness(family="halfcheetah_vel", num_tasks=2, horizon=HORIZON, seed=SEED, switch_settle_s=0.1)
    specs = reference_tasks("halfcheetah_vel", 2, horizon=HORIZON)
    rng = np.random.default_rng(123)
    actions0 = rng.uniform(-1, 1, size=(12, 6))   # 12 steps: episodes of 5, 5 and 2
    actions1 = rng.uniform(-1, 1, size=(7, 6))

    h.drive_lockstep(actions0)
    d = h.driver
    assert d.tasks == [specs[0]]  # the simulator waited for this reader to acknowledge it
    assert d.events.index(("task", 0)) < d.events.index(("transition", 0))
    obs0, vec0, ep0 = expected_rollout(specs[0], SEED, actions0)
    assert len(d.transitions) == 12
    for i, (got, want) in enumerate(zip(d.transitions, vec0, strict=True)):
        np.testing.assert_array_equal(got, want, err_msg=f"task 0 transition {i}")
    for i, (got, want) in enumerate(zip(d.obs, obs0, strict=True)):
        np.testing.assert_array_equal(got, want, err_msg=f"task 0 observation {i}")
    fields = TaskSimulator(specs[0]).layout.unpack(np.stack(d.transitions))
    assert fields["seq"].tolist() == list(range(12))
    assert fields["episode"].tolist() == [0] * 5 + [1] * 5 + [2] * 2
    assert fields["step"].tolist() == [0, 1, 2, 3, 4] * 2 + [0, 1]
    assert fields["truncated"].tolist() == ([0.0] * 4 + [1.0]) * 2 + [0.0] * 2
    h.spin_until(lambda: len(d.episodes) == 2, what="two episode returns")
    np.testing.assert_allclose(d.episodes, ep0, rtol=0, atol=0)

    # Switch through the service: the new spec arrives before any transition of the new task,
    # and seq/episode/step start again from 0.
    n_events = len(d.events)
    reply = h.call(Trigger, "/simulator/next_task", Trigger.Request())
    assert reply.success, reply.message
    assert h.sim.get_parameter("task_index").value == 1
    h.drive_lockstep(actions1, after_obs=13)  # observation 12 was task 0's last, left unanswered
    assert d.tasks == specs
    task_at = d.events.index(("task", 1))
    first_new = d.events.index(("transition", 12))
    assert n_events <= task_at < first_new, "the new task spec must arrive before its transitions"
    obs1, vec1, _ = expected_rollout(specs[1], SEED, actions1)
    for i, (got, want) in enumerate(zip(d.transitions[12:], vec1, strict=True)):
        np.testing.assert_array_equal(got, want, err_msg=f"task 1 transition {i}")
    for i, (got, want) in enumerate(zip(d.obs[13:], obs1, strict=True)):
        np.testing.assert_array_equal(got, want, err_msg=f"task 1 observation {i}")
    assert vec1[0][0] == 0  # seq restarted

    # /clock counts simulated time over all tasks: 19 steps of 0.05 s, never going back.
    h.spin_until(lambda: d.clock_ns and d.clock_ns[-1] == 19 * 50_000_000, what="clock at 19 steps")
    assert all(b >= a for a, b in zip(d.clock_ns, d.clock_ns[1:], strict=False))

    # No further task: refused with the reason. Reset restarts the current task at seq 0.
    reply = h.call(Trigger, "/simulator/next_task", Trigger.Request())
    assert not reply.success and "last task" in reply.message
    n_obs = len(d.obs)
    reply = h.call(Trigger, "/simulator/reset", Trigger.Request())
    assert reply.success, reply.message
    h.drive_lockstep(actions1[:2], after_obs=n_obs)
    assert d.tasks[-1] == specs[1] and len(d.tasks) == 3  # the reset re-announces the task
    np.testing.assert_array_equal(np.stack(d.transitions[-2:]), np.stack(vec1[:2]))


def test_late_acting_node_gets_the_pending_observation_once_and_pause_holds_the_action(harness):
    h = harness(horizon=HORIZON, seed=SEED)
    d = h.driver
    h.spin_until(lambda: len(d.obs) == 1, what="the first observation")
    late = Driver(h.context, name="late_policy")  # joins after the observation was published
    h.executor.add_node(late)
    try:
        h.spin_until(lambda: len(late.obs) == 1, what="the latched observation for the late node")
        h.spin_for(0.2)
        assert len(late.obs) == 1 and len(d.obs) == 1, "replayed once to the late node, no duplicate to others"
        np.testing.assert_array_equal(late.obs[0], d.obs[0])
        h.spin_until(lambda: late.action_pub.get_subscription_count() > 0, what="late node's action match")
        assert h.call(SetBool, "/simulator/pause", SetBool.Request(data=True)).success
        late.act(np.full(6, 0.25))
        h.spin_for(0.2)
        assert d.transitions == [], "paused: no step"
        assert h.call(SetBool, "/simulator/pause", SetBool.Request(data=False)).success
        h.spin_until(lambda: len(d.transitions) == 1 and len(late.obs) == 2, what="the held action stepped")
        want = expected_rollout(reference_tasks("halfcheetah_vel", 1, horizon=HORIZON)[0], SEED, [np.full(6, 0.25)])
        np.testing.assert_array_equal(d.transitions[0], want[1][0])
    finally:
        h.executor.remove_node(late)
        late.destroy_node()


def test_bad_actions_are_rejected_counted_and_the_node_still_steps(harness):
    h = harness(horizon=HORIZON, seed=SEED, diagnostics_period_s=0.1)
    d = h.driver
    h.wait_matched()
    h.spin_until(lambda: len(d.obs) == 1, what="the first observation")
    bad = [np.zeros(5), np.array([0, 0, np.nan, 0, 0, 0]), np.array([0, 0, 0, np.inf, 0, 0]), np.full(6, 1.5)]
    for i, action in enumerate(bad):
        d.act(action)
        # Lockstep: no step, the same observation once more so that the policy can answer anew.
        h.spin_until(lambda i=i: len(d.obs) == i + 2, what=f"the observation re-sent after bad action {i}")
        np.testing.assert_array_equal(d.obs[-1], d.obs[0])
    assert d.transitions == []
    d.act(np.full(6, 0.5))
    h.spin_until(lambda: len(d.transitions) == 1, what="a step after the bad actions")
    assert d.transitions[0][0] == 0  # seq 0: the rejected ones never stepped
    diag = h.latest_diagnostics(steps=1)
    assert (diag["rejected_wrong_length"], diag["rejected_not_finite"], diag["rejected_out_of_bounds"],
            diag["rejected_total"]) == ("1", "2", "1", "4")

    # With clip_actions an out-of-bounds action is clipped (and counted), NaN is still refused.
    assert h.sim.set_parameters([Parameter("clip_actions", value=True)])[0].successful
    d.act(np.full(6, 3.0))
    h.spin_until(lambda: len(d.transitions) == 2, what="a clipped step")
    layout = TaskSimulator(reference_tasks("halfcheetah_vel", 1)[0]).layout
    np.testing.assert_array_equal(layout.unpack(d.transitions[1])["action"], np.ones(6))
    d.act(np.full(6, np.nan))
    diag = h.latest_diagnostics(steps=2, clipped_actions=1, rejected_not_finite=3)
    assert diag["rejected_total"] == "5"


def test_realtime_holds_the_last_action_and_counts_missed_steps(harness):
    h = harness(mode="realtime", rate_hz=100.0, horizon=1000, diagnostics_period_s=0.1)
    d = h.driver
    h.wait_matched()
    h.spin_until(lambda: len(d.transitions) >= 10, what="steps without any action")
    layout = TaskSimulator(reference_tasks("halfcheetah_vel", 1)[0]).layout
    early = layout.unpack(np.stack(d.transitions[:10]))
    np.testing.assert_array_equal(early["action"], np.zeros((10, 6)))  # zeros before the first action
    held = np.linspace(-0.5, 0.5, 6)
    d.act(held)
    n = len(d.transitions)
    h.spin_until(lambda: len(d.transitions) >= n + 15, what="steps after one action")
    later = layout.unpack(np.stack(d.transitions[n + 3:]))
    np.testing.assert_array_equal(later["action"], np.tile(held, (len(later["action"]), 1)))  # zero-order hold
    h.spin_until(lambda: d.diagnostics and int(d.diagnostics[-1]["steps"]) > 20, what="a report after 20 steps")
    diag = d.diagnostics[-1]
    # Every step but the one that consumed the single action was missed.
    assert int(diag["missed_actions"]) == int(diag["steps"]) - 1
    assert d.diagnostics[-1]["_message"].startswith("running")

    # Pause stops the clock of the simulation; unpause resumes it.
    assert h.call(SetBool, "/simulator/pause", SetBool.Request(data=True)).success
    h.spin_for(0.1)
    paused_at = len(d.transitions)
    h.spin_for(0.2)
    assert len(d.transitions) == paused_at
    assert h.call(SetBool, "/simulator/pause", SetBool.Request(data=False)).success
    h.spin_until(lambda: len(d.transitions) > paused_at + 5, what="steps after unpausing")


def test_invalid_parameters_are_refused_with_the_reason(harness):
    h = harness(family="halfcheetah_vel", num_tasks=3, horizon=HORIZON)
    h.spin_until(lambda: len(h.driver.tasks) == 1, what="the latched task")
    cases = {
        "task_index": (7, "task_index 7 is outside"),
        "mode": ("fast", "mode must be one of"),
        "rate_hz": (-5.0, "rate_hz"),
        "task_file": ("no_such_tasks.yaml", "no_such_tasks.yaml"),
        "family": ("pendulum", "unknown"),
        "seed": (-1, "seed"),
        "num_tasks": (9, "5 reference tasks"),
        "use_sim_time": (True, "use_sim_time"),
    }
    for name, (value, reason) in cases.items():
        result = h.sim.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, f"{name}={value!r} was accepted"
        assert reason in result.reason, f"{name}: {result.reason}"
    assert h.sim.get_parameter("task_index").value == 0
    assert h.sim.get_parameter("mode").value == "lockstep"
    assert h.sim.set_parameters([Parameter("task_index", value=2)])[0].successful  # a valid switch

    # The same through the ROS parameter service, as `ros2 param set` does it.
    client = AsyncParameterClient(h.driver, "simulator")
    assert client.wait_for_services(timeout_sec=5.0)
    for param in (Parameter("task_file", value="tasks_halfcheetah_vel.yaml"), Parameter("horizon", value=0)):
        n_tasks = len(h.driver.tasks)
        future = client.set_parameters([param])
        h.executor.spin_until_future_complete(future, timeout_sec=5.0)
        result = future.result().results[0]
        assert result.successful, (param.name, result.reason)
        h.spin_until(lambda n=n_tasks: len(h.driver.tasks) > n, what=f"the restart after setting {param.name}")
    future = client.set_parameters([Parameter("task_index", value=5)])
    h.executor.spin_until_future_complete(future, timeout_sec=5.0)
    refused = future.result().results[0]
    assert not refused.successful and "outside the task sequence (0..4)" in refused.reason
    want = reference_tasks("halfcheetah_vel", 3)[2]  # from the file, horizon back to the file's 200
    h.spin_until(lambda: h.driver.tasks[-1:] == [want], what="the task spec of the last restart")
    assert [t.index for t in h.driver.tasks] == [0, 2, 2, 2]  # one announcement per restart


def _set_as_ros2_param_set(h: Harness, name: str, value):
    """One parameter through the node's parameter service, as `ros2 param set` sends it; its result."""
    client = AsyncParameterClient(h.driver, "simulator")
    assert client.wait_for_services(timeout_sec=5.0)
    future = client.set_parameters([Parameter(name, value=value)])
    h.executor.spin_until_future_complete(future, timeout_sec=5.0)
    return future.result().results[0]


def _family_parameters(h: Harness) -> tuple:
    return tuple(h.sim.get_parameter(k).value for k in ("family", "num_tasks", "sample_seed"))


def test_the_family_parameters_show_the_task_file_in_effect(harness):
    """`ros2 param set /simulator task_file tasks_hopper_vel.yaml` left `family` reading the old family: now
    family/num_tasks/sample_seed show the file's sequence, and a value that would have no effect is refused."""
    h = harness(family="halfcheetah_vel", num_tasks=3, horizon=HORIZON)
    h.spin_until(lambda: len(h.driver.tasks) == 1, what="the latched task")
    assert _family_parameters(h) == ("halfcheetah_vel", 3, -1)
    assert _set_as_ros2_param_set(h, "task_file", "tasks_hopper_vel.yaml").successful
    assert _family_parameters(h) == ("hopper_vel", 5, -1)
    h.spin_until(lambda: h.driver.tasks[-1].family == "hopper_vel", what="the hopper task after the switch")
    refused = _set_as_ros2_param_set(h, "family", "walker_params")
    assert not refused.successful and "family='walker_params' has no effect while task_file is set" in refused.reason
    assert _set_as_ros2_param_set(h, "family", "hopper_vel").successful      # what the file gives: no change
    assert _family_parameters(h) == ("hopper_vel", 5, -1)
    # Cleared, the family parameters as they read take effect: the file's family, its five reference tasks.
    assert _set_as_ros2_param_set(h, "task_file", "").successful
    assert _family_parameters(h) == ("hopper_vel", 5, -1) and len(h.sim.params.derived) == 5
    assert h.sim.set_parameters_atomically([Parameter("family", value="swimmer_dir"),
                                            Parameter("num_tasks", value=2)]).successful
    assert [t.family for t in h.sim.params.derived] == ["swimmer_dir"] * 2

    started = harness(task_file="tasks_walker_params.yaml")   # at start-up the same (a second /simulator)
    assert _family_parameters(started) == ("walker_params", 5, -1)


def test_start_up_and_run_time_values_are_judged_by_the_same_check(harness, rclpy_context):
    """A value refused by `ros2 param set` is refused with the same words at start-up (-p), and the other way
    round: one check judges both."""
    h = harness(family="halfcheetah_vel", num_tasks=3)
    cases = [{"task_index": 7}, {"mode": "fast"}, {"family": "pendulum"}, {"num_tasks": 9},
             {"task_file": "tasks_hopper_vel.yaml", "num_tasks": 2}]
    for values in cases:
        run_time = h.sim.set_parameters_atomically([Parameter(k, value=v) for k, v in values.items()])
        assert not run_time.successful, values
        with pytest.raises(ConfigError) as start_up:
            SimulatorNode(context=rclpy_context, parameter_overrides=[
                Parameter("num_tasks", value=3), *[Parameter(k, value=v) for k, v in values.items()]])
        assert str(start_up.value) == run_time.reason, values


def _subprocess_env() -> dict[str, str]:
    env = dict(os.environ)  # ROS_DOMAIN_ID / discovery range from conftest
    venv = pathlib.Path(sys.executable).resolve().parents[1]
    env["AMENT_PREFIX_PATH"] = f"{ROOT / 'install' / 'cugro_ros'}:{venv}"
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_installed_executable_publishes_and_exits_cleanly(rclpy_context, sig):
    assert INSTALLED.exists(), f"{INSTALLED} missing: run `bash scripts/setup.sh` (colcon build) first"
    # What `ros2 run cugro_ros simulator` does: source the colcon install, exec the executable.
    command = (f". {ROOT / 'install' / 'local_setup.bash'} && exec {INSTALLED} --ros-args "
               f"--params-file {ROOT / 'config' / 'simulator.yaml'} -p horizon:=5 -p task_index:=1")
    proc = subprocess.Popen(["bash", "-c", command], env=_subprocess_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    driver = Driver(rclpy_context, name="probe")
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(driver)
    try:
        deadline = time.monotonic() + 20.0
        while not (driver.tasks and driver.obs) and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        assert proc.poll() is None, f"simulator exited early: {proc.communicate()[1]}"
        assert driver.tasks and driver.obs, "no latched task / observation from the installed simulator"
        assert driver.tasks[0] == reference_tasks("halfcheetah_vel", 2, horizon=5)[1]
        while driver.action_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        driver.act(np.zeros(6))
        while not driver.transitions and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(driver.transitions) == 1
    finally:
        executor.shutdown()
        driver.destroy_node()
        if proc.poll() is None:
            proc.send_signal(sig)
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    assert proc.returncode == 0, f"exit code {proc.returncode}\n{err}"
    assert "Traceback" not in err, err


@pytest.mark.parametrize("override, reason", [("task_file:=missing_tasks.yaml", "missing_tasks.yaml"),
                                              ("rate_hz:=50", "rate_hz"), ("mode:=turbo", "mode must be one of")],
                         ids=["missing-file", "int-for-double", "bad-mode"])
def test_invalid_startup_configuration_exits_1_with_the_reason(override, reason):
    result = subprocess.run(
        [sys.executable, "-m", "cugro_ros.ros.nodes.simulator", "--ros-args", "-p", override],
        env=_subprocess_env() | {"PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=30)
    assert result.returncode == 1, result.stderr
    assert reason in result.stderr and "Traceback" not in result.stderr, result.stderr
