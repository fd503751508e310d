"""The nodes driven from outside, as other people's code drives them: clients with rclpy's default QoS,
installed executables started by hand in any order and restarted, Ctrl-C as launch delivers it (two
SIGINTs), hostile numbers. The launch file itself, with the shipped profile's relative paths in one
working directory, runs under the real `ros2 launch` in test/test_launch_file.py."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from helpers import tiny_run_dir
from node_process import ROOT, NodeProcess
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String

from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.tasks import reference_tasks

DEFAULT_QOS = 10   # what rclpy gives `create_publisher(T, topic, 10)`: RELIABLE, VOLATILE, KEEP_LAST 10


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A real 2-task HalfCheetah-Vel run directory (task_00/, task_01/)."""
    return tiny_run_dir(tmp_path_factory.mktemp("outside_run") / "ckpt")


class Client(Node):
    """Someone's robot code: every publisher and subscriber with rclpy's default QoS (depth 10)."""

    def __init__(self, context, namespace: str = ""):
        super().__init__("outside_client", namespace=namespace, context=context)
        self.obs_pub = self.create_publisher(Float64MultiArray, "observation", DEFAULT_QOS)
        self.actions: list[np.ndarray] = []
        self.transitions = 0
        self.diagnostics: dict[str, list[tuple[int, str, dict]]] = {}
        self.create_subscription(Float64MultiArray, "action", lambda m: self.actions.append(np.array(m.data)),
                                 DEFAULT_QOS)
        self.create_subscription(Float64MultiArray, "transition", self._on_transition, DEFAULT_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, DEFAULT_QOS)
        self.spinner = SingleThreadedExecutor(context=context)
        self.spinner.add_node(self)

    def _on_transition(self, msg) -> None:
        self.transitions += 1

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            self.diagnostics.setdefault(s.hardware_id, []).append(
                (s.level[0], s.message, {kv.key: kv.value for kv in s.values}))

    def spin_until(self, condition, what: str, timeout: float = 30.0, procs: tuple[NodeProcess, ...] = ()) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            for p in procs:
                assert p.alive(), f"{p.name} exited ({p.proc.returncode}):\n{p.output()[-3000:]}"
            assert time.monotonic() < deadline, f"timed out after {timeout} s waiting for {what}"
            self.spinner.spin_once(timeout_sec=0.02)

    def last_diag(self, hardware_id: str, proc: NodeProcess | None = None) -> tuple[int, str, dict] | None:
        """The newest report under `hardware_id`; of the process `proc` only, where given (a node restarted
        under the same name reports under the same hardware_id, and an old process's report can come late)."""
        reports = [d for d in self.diagnostics.get(hardware_id, [])
                   if proc is None or d[2].get("pid") == str(proc.proc.pid)]
        return (reports or [None])[-1]

    def close(self) -> None:
        self.spinner.shutdown()
        self.destroy_node()


@pytest.fixture
def client(rclpy_context):
    made: list[Client] = []

    def make(**kwargs) -> Client:
        made.append(Client(rclpy_context, **kwargs))
        return made[-1]

    yield make
    for c in made:
        c.close()


@pytest.fixture
def processes():
    started: list[NodeProcess] = []
    yield started
    for p in started:
        if p.alive():
            p.kill()


def test_a_default_qos_client_gets_actions_and_hostile_numbers_never_give_a_non_finite_one(
        run_dir, client, processes, tmp_path):
    policy = NodeProcess("policy", "-p", f"checkpoint:={run_dir}", "-p", "task_index:=0",
                         "-p", "diagnostics_period_s:=0.2", cwd=tmp_path, log=tmp_path / "policy.log")
    processes.append(policy)
    c = client()
    c.spin_until(lambda: c.obs_pub.get_subscription_count() > 0 and c.count_publishers("action") > 0,
                 "the policy's observation subscription to match a default-QoS publisher", procs=(policy,))
    obs = scripted_dataset(reference_tasks("halfcheetah_vel", 1, horizon=20)[0], 3, seed=0).obs

    def send(vector) -> None:
        msg = Float64MultiArray()
        msg.data = [float(v) for v in vector]
        c.obs_pub.publish(msg)

    # Sent again each second until answered, as a robot streams them: the graph showing the policy's
    # action publisher does not mean its writer has matched this reader yet, and a VOLATILE action
    # published before that is lost to this client (30 s without one, once in a full CI run).
    last_sent = 0.0

    def answered_or_resent() -> bool:
        nonlocal last_sent
        if c.actions:
            return True
        if time.monotonic() - last_sent > 1.0:
            send(obs[0])
            last_sent = time.monotonic()
        return False

    c.spin_until(answered_or_resent, "an action for a default-QoS observation", procs=(policy,))
    n_answered = len(c.actions)
    hostile = {"overflow": [np.full(17, 3.5e38), np.full(17, -1e300)],
               "not_finite": [np.full(17, np.nan), np.r_[obs[1][:-1], np.inf]]}
    for vectors in hostile.values():
        for v in vectors:
            send(v)
    send(np.full(17, 1e38))      # inside float32's range; normalised it may overflow: refused or finite, never NaN
    send(obs[1])
    c.spin_until(lambda: (d := c.last_diag("policy")) is not None and int(d[2]["rejected_overflow"]) == 2
                 and int(d[2]["rejected_not_finite"]) == 2 and int(d[2]["actions"]) >= n_answered + 1
                 and len(c.actions) >= n_answered + 1,
                 "the hostile observations counted and the next good one answered", procs=(policy,))
    assert len(c.actions) >= n_answered + 1 and all(a.shape == (6,) and np.all(np.isfinite(a)) for a in c.actions)
    # The report of the period in which the last of them was rejected warns (a later period's report,
    # with nothing new rejected, is OK again: which one came last depended on timing).
    level, message, values = next(d for d in c.diagnostics["policy"]
                                  if int(d[2]["rejected_overflow"]) == 2 and int(d[2]["rejected_not_finite"]) == 2)
    assert level == 1 and "rejected" in message, (level, message)
    policy.stop_and_check_clean()


def _simulator(cwd: Path, log_name: str) -> NodeProcess:
    return NodeProcess("simulator", "-p", "num_tasks:=2", "-p", "horizon:=20", "-p", "diagnostics_period_s:=0.2",
                       cwd=cwd, log=cwd / log_name)


def _policy(run_dir: Path, cwd: Path, log_name: str) -> NodeProcess:
    return NodeProcess("policy", "-p", f"checkpoint:={run_dir}", "-p", "diagnostics_period_s:=0.2",
                       cwd=cwd, log=cwd / log_name)


def test_policy_and_simulator_in_any_start_order_and_restarts_never_stall(run_dir, client, processes, tmp_path):
    c = client()

    def flows(what: str, *procs: NodeProcess, n: int = 15) -> None:
        start = c.transitions
        c.spin_until(lambda: c.transitions >= start + n, f"{n} lockstep steps: {what}", timeout=40, procs=procs)

    # Simulator first: it waits for an observation subscriber; the policy starts by hand later.
    sim = _simulator(tmp_path, "sim0.log")
    processes.append(sim)
    c.spin_until(lambda: (d := c.last_diag("simulator")) is not None and "subscriber" in d[1],
                 "the simulator waiting for a subscriber", procs=(sim,))
    policy = _policy(run_dir, tmp_path, "policy0.log")
    processes.append(policy)
    flows("simulator started first", sim, policy)

    # Ctrl-C the policy while the simulator waits on it: the simulator reports the stall, a restarted
    # policy (VOLATILE subscriber, so no latched replay) gets the waiting observation again.
    for k, stop in enumerate(("sigint", "sigkill", "sigint")):
        if stop == "sigint":
            policy.stop_and_check_clean()
        else:
            policy.kill()
        c.spin_until(lambda: (d := c.last_diag("simulator")) is not None and d[0] == 1
                     and d[1].startswith("waiting for an action"), "the simulator's WARN for the stall", procs=(sim,))
        policy = _policy(run_dir, tmp_path, f"policy{k + 1}.log")
        processes.append(policy)
        flows(f"policy restarted after {stop}", sim, policy)
    c.spin_until(lambda: int(c.last_diag("simulator")[2]["resent_observations"]) >= 3,
                 "the simulator's count of resent observations", procs=(sim,))

    # Policy first: a new simulator started after it.
    sim.stop_and_check_clean()
    sim = _simulator(tmp_path, "sim1.log")
    processes.append(sim)
    flows("policy started first", sim, policy)
    c.spin_until(lambda: c.last_diag("policy", policy) is not None, "a report of the running policy",
                 procs=(sim, policy))
    d = c.last_diag("policy", policy)
    assert d[0] == 0 and d[1] == "serving head 0", d
    policy.stop_and_check_clean()
    sim.stop_and_check_clean()


def test_the_policy_reports_an_observation_that_waits_and_answers_it_when_a_checkpoint_comes(
        run_dir, client, processes, rclpy_context, tmp_path):
    """No checkpoint yet (a learner that has not announced one): the observation waits, /diagnostics say
    ERROR with how long, and the first announcement answers it; the lockstep loop never stalls."""
    sim = _simulator(tmp_path, "sim.log")
    policy = NodeProcess("policy", "-p", f"checkpoint_roots:=[{run_dir}]", "-p", "diagnostics_period_s:=0.2",
                         cwd=tmp_path, log=tmp_path / "policy.log")
    processes.extend([sim, policy])
    c = client()
    c.spin_until(lambda: (d := c.last_diag("policy")) is not None and d[0] == 2 and "waits unanswered" in d[1],
                 "the policy's ERROR for a waiting observation", procs=(sim, policy))
    announcer = Node("announcer", context=rclpy_context)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = announcer.create_publisher(String, "checkpoint", latched)   # as the learner announces (latched)
    pub.publish(String(data=json.dumps({"path": str(run_dir / "task_01")})))
    try:
        start = c.transitions
        c.spin_until(lambda: c.transitions >= start + 10, "steps after the checkpoint came", procs=(sim, policy))
        c.spin_until(lambda: c.last_diag("policy")[0] == 0, "the policy's OK", procs=(sim, policy))
        assert int(c.last_diag("policy")[2]["answered_late"]) == 1
    finally:
        announcer.destroy_node()
    policy.stop_and_check_clean()
    sim.stop_and_check_clean()


def _damaged_copy(run_dir: Path, tmp_path: Path) -> Path:
    """A complete checkpoint whose behavior weights were overwritten (a disk fault, a bad copy)."""
    import shutil

    bad = tmp_path / "damaged" / "task_01"
    shutil.copytree(run_dir / "task_01", bad)
    (bad / "behavior.pt").write_bytes(b"not a torch file" * 64)
    return bad


def _set(node: Node, target: str, name: str, value):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    pc = AsyncParameterClient(node, target)
    assert pc.wait_for_services(timeout_sec=20.0), f"{target}'s parameter services"
    future = pc.set_parameters([Parameter(name, value=value)])
    node.spinner.spin_until_future_complete(future, timeout_sec=30.0)
    result = future.result().results[0]
    got = pc.get_parameters([name])
    node.spinner.spin_until_future_complete(got, timeout_sec=10.0)
    value_msg = got.result().values[0]
    shown = {1: value_msg.bool_value, 2: value_msg.integer_value, 3: value_msg.double_value,
             4: value_msg.string_value}.get(value_msg.type)
    return result, shown


def test_run_time_parameter_sets_are_refused_with_the_reason_or_applied(run_dir, client, processes, tmp_path):
    # The shipped parameter file by its relative path from the package root, as a user's shell has it.
    sim = NodeProcess("simulator", "--params-file", "config/simulator.yaml", "-p", "diagnostics_period_s:=0.2",
                      cwd=ROOT, log=tmp_path / "sim.log")
    policy = _policy(run_dir, tmp_path, "policy.log")
    processes.extend([sim, policy])
    c = client()
    c.spin_until(lambda: c.transitions >= 5, "steps from the shipped simulator.yaml", procs=(sim, policy))
    for name, value, reason in (("family", "nosuchfamily", "unknown task family"),
                                ("num_tasks", 9, "has 5 reference tasks"),
                                ("family", "hopper_vel", "no effect while task_file is set")):
        result, shown = _set(c, "/simulator", name, value)
        assert not result.successful and reason in result.reason, (name, result.reason)
        assert shown == {"family": "halfcheetah_vel", "num_tasks": 5}[name]   # the task file's, in effect
    assert sim.output().count("task 1/5") == 1, sim.output()   # refused: the task was not restarted

    bad = _damaged_copy(run_dir, tmp_path)
    result, shown = _set(c, "/policy", "checkpoint", str(bad))
    assert not result.successful and str(bad) in result.reason and "failed to load" in result.reason, result.reason
    assert shown == str(run_dir), shown                      # still what is in service
    result, shown = _set(c, "/policy", "task_index", 5)
    assert not result.successful and "not learned" in result.reason, result.reason
    result, shown = _set(c, "/policy", "checkpoint", str(run_dir / "task_00"))
    assert result.successful, result.reason
    assert shown == str((run_dir / "task_00").resolve())
    start = c.transitions
    c.spin_until(lambda: c.transitions >= start + 5, "steps with the checkpoint set at run time", procs=(sim, policy))
    policy.stop_and_check_clean()
    sim.stop_and_check_clean()


def test_a_damaged_checkpoint_at_start_up_is_one_line_naming_the_file(run_dir, tmp_path):
    bad = _damaged_copy(run_dir, tmp_path)
    policy = NodeProcess("policy", "-p", f"checkpoint:={bad}", cwd=tmp_path, log=tmp_path / "policy.log")
    code = policy.wait(60)
    out = policy.output()
    assert code == 1, out
    assert "Traceback" not in out and f"checkpoint {bad} failed to load" in out, out
    assert len([line for line in out.splitlines() if "failed to load" in line]) == 1, out


# One bad start-up value per node, typed by hand after `ros2 run`: out of a declared range, of another type,
# or refused by our own checks. Each is one line naming the parameter and the node's exit code, no traceback
# (the learner's refused profile raised AttributeError from its shutdown; rclpy's range and type refusals were
# tracebacks in the policy, learner and recorder).
@pytest.mark.parametrize("executable, value, named, code", [
    ("learner", "config:=no_such_profile", "unknown config profile 'no_such_profile'", 1),
    ("learner", "progress_period_s:=-1.0", "progress_period_s", 1),
    ("policy", "num_candidates:=-1", "num_candidates", 1),
    ("policy", "num_candidates:=many", "expecting type 'INTEGER'", 1),
    ("recorder", "chunk_transitions:=0", "chunk_transitions", 2),
    ("simulator", "rate_hz:=50", "expecting type 'DOUBLE'", 1),
    ("collector", "seed:=abc", "expecting type 'INTEGER'", 1),
])
def test_a_bad_start_up_value_is_one_line_and_the_exit_code(tmp_path, executable, value, named, code):
    node = NodeProcess(executable, "-p", value, cwd=tmp_path, log=tmp_path / f"{executable}.log")
    got = node.wait(60)
    out = node.output()
    assert got == code, out
    assert "Traceback" not in out and named in out, out
    line = next(line for line in out.splitlines() if named in line)
    assert line.startswith(f"{executable}: invalid "), out
