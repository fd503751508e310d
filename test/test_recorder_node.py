"""The recorder node over real rclpy/Fast DDS: one file per task equal to what was published,
returns from the collector's report, announcements, bad input counted, parameter validation,
SIGINT/SIGTERM finish the file, and `kill -9` is recovered by `cugro dataset recover`."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import helpers
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from helpers import NodeHarness
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String

from cugro_ros.core.data import msg_defs
from cugro_ros.core.data.dataset import DatasetError
from cugro_ros.core.data.mcap_io import dataset_info, read_dataset, recover_file
from cugro_ros.core.simulation import TaskSimulator
from cugro_ros.core.tasks import TaskSpec, reference_tasks
from cugro_ros.ros import common
from cugro_ros.ros.nodes.recorder import ConfigError, RecorderNode

ROOT = Path(__file__).resolve().parents[1]
ANNOUNCE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def rollout(spec: TaskSpec, n: int, seed: int) -> tuple[TaskSimulator, np.ndarray]:
    """n transition vectors of a real rollout (random actions), as the simulator packs them."""
    sim = TaskSimulator(spec, seed=seed)
    rng = np.random.default_rng(seed)
    vectors = np.array([sim.pack(sim.step(rng.uniform(sim.action_low, sim.action_high))) for _ in range(n)])
    sim.close()
    return sim, vectors


class Source(Node):
    """Publishes task specs and transition messages as the simulator does; listens to the recorder."""

    def __init__(self, context):
        super().__init__("source", context=context)
        self.task_pub = self.create_publisher(String, common.TASK_TOPIC, common.LATCHED_QOS)
        self.tr_pub = self.create_publisher(Float64MultiArray, common.TRANSITION_TOPIC, common.STREAM_QOS)
        self.done_pub = self.create_publisher(String, "collector/done", common.LATCHED_QOS)
        self.announcements: list[dict] = []
        self.diagnostics: list[tuple[int, dict]] = []
        self.create_subscription(String, common.DATASET_TOPIC,
                                 lambda m: self.announcements.append(json.loads(m.data)), ANNOUNCE_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.hardware_id == "recorder":
                self.diagnostics.append((s.level[0], {kv.key: kv.value for kv in s.values}))


class Harness(NodeHarness):
    def __init__(self, context, tmp_path: Path, **params):
        overrides = [Parameter(k, value=v) for k, v in {"output_dir": str(tmp_path), "file_pattern": "t{index}.mcap",
                                                          "diagnostics_period_s": 0.2, **params}.items()]
        self.recorder = RecorderNode(context=context, parameter_overrides=overrides)
        self.source = Source(context)
        super().__init__(context, self.recorder, self.source)

    def describe(self) -> str:
        return f"stats {self.recorder.stats()}"

    def publish_task(self, spec: TaskSpec) -> None:
        self.source.task_pub.publish(common.task_msg(spec))

    def publish(self, layout, vectors: np.ndarray, burst: int = 25) -> None:
        start = self.recorder.stats()["received"]
        for i, v in enumerate(vectors):
            self.source.tr_pub.publish(common.transition_msg(layout, v))
            if (i + 1) % burst == 0:
                self.spin_until(lambda i=i: self.recorder.stats()["received"] >= start + i + 1, what="delivery")



@pytest.fixture
def harness(rclpy_context, tmp_path):
    created = []

    def make(**params) -> Harness:
        h = Harness(rclpy_context, tmp_path, **params)
        created.append(h)
        return h

    yield make
    for h in created:
        h.close()


def test_one_file_per_task_equal_to_what_was_published(harness, tmp_path: Path):
    h = harness(chunk_transitions=40)
    specs = reference_tasks("hopper_vel", 2, horizon=30)
    h.spin_until(lambda: h.source.tr_pub.get_subscription_count() > 0, what="recorder subscription")
    published = []
    for k, (spec, n) in enumerate(zip(specs, (130, 70), strict=True)):
        sim, vectors = rollout(spec, n, seed=k)
        h.publish_task(spec)
        h.spin_until(lambda spec=spec: h.recorder.recording.current is not None
                     and h.recorder.recording.current.spec == spec, what=f"file for task {k}")
        h.publish(sim.layout, vectors)
        if k == 0:  # the collector's report: its returns go into task 0's file, which it ends (finish_on_report)
            h.source.done_pub.publish(String(data=json.dumps({"task": spec.to_dict(), "behavior_return": 12.5,
                                                              "random_return": -3.0, "transitions": n})))
            h.spin_until(lambda: len(h.source.announcements) == 1, what="task 0's file finished by its report")
            assert h.source.announcements[0]["behavior_return"] == 12.5
        published.append(vectors)
    h.spin_until(lambda: h.recorder.stats()["written"] == 200, what="200 transitions written")
    h.spin_until(lambda: len(h.source.announcements) >= 1, what="announcement of task 0's file")
    h.recorder.finish()
    h.spin_until(lambda: len(h.source.announcements) == 2, what="announcement of task 1's file")

    for k, spec in enumerate(specs):
        path = tmp_path / f"t{k}.mcap"
        ds = read_dataset(path)
        assert ds.spec == spec
        v = published[k]
        layout = TaskSimulator(spec).layout
        f = layout.unpack(v)
        np.testing.assert_array_equal(ds.obs, f["obs"])
        np.testing.assert_array_equal(ds.actions, f["action"])
        np.testing.assert_array_equal(ds.rewards, f["reward"])
        np.testing.assert_array_equal(ds.next_obs, f["next_obs"])
        np.testing.assert_array_equal(ds.terminated, f["terminated"].astype(bool))
        np.testing.assert_array_equal(ds.truncated, f["truncated"].astype(bool))
        np.testing.assert_array_equal(ds.episode, f["episode"].astype(np.int64))
        np.testing.assert_array_equal(ds.step, f["step"].astype(np.int64))
        assert ds.metadata["per_file"][0]["seq_gaps"] == 0
        a = h.source.announcements[k]
        assert a["path"] == str(path) and a["transitions"] == len(v) and TaskSpec.from_dict(a["task_spec"]) == spec
    assert read_dataset(tmp_path / "t0.mcap").behavior_return == 12.5
    assert np.isnan(read_dataset(tmp_path / "t1.mcap").behavior_return)
    assert h.source.announcements[1]["datasets"] == [str(tmp_path / "t0.mcap"), str(tmp_path / "t1.mcap")]
    info = dataset_info(tmp_path / "t0.mcap")
    tr = next(c for c in info["channels"] if c["topic"] == "/transition")
    # The publisher's offer as the graph reports it (Fast DDS does not report history/depth).
    assert tr["qos"][0]["reliability"] == "reliable" and tr["qos"][0]["durability"] == "volatile"
    # The hash the graph reports for the publisher equals the one a written file carries.
    assert tr["type_hash"] == msg_defs.TYPE_HASH[msg_defs.FLOAT64_MULTI_ARRAY]
    assert info["chunks"] >= 130 // 40


def test_bad_input_is_rejected_counted_and_reported(harness, tmp_path: Path):
    h = harness()
    spec = reference_tasks("hopper_vel", 1, horizon=30)[0]
    sim, vectors = rollout(spec, 20, seed=1)
    h.spin_until(lambda: h.source.tr_pub.get_subscription_count() > 0, what="recorder subscription")
    h.publish_task(spec)
    h.spin_until(lambda: h.recorder.recording.current is not None, what="file opened")
    h.publish(sim.layout, vectors[:10], burst=10)
    h.source.tr_pub.publish(common.array_msg([1.0, 2.0, 3.0], [("bogus", 3, 3)]))  # not a transition
    h.source.task_pub.publish(String(data='{"family": "no_such_family", "index": 0}'))
    h.publish(sim.layout, vectors[10:], burst=10)
    h.spin_until(lambda: h.recorder.stats()["rejected"] == 1 and h.recorder.stats()["rejected_tasks"] == 1,
                 what="rejections counted")
    h.spin_until(lambda: any(level == 1 and d["rejected"] == "1" for level, d in h.source.diagnostics),
                 what="a WARN diagnostic with the rejection")
    h.recorder.finish()
    ds = read_dataset(tmp_path / "t0.mcap")
    assert len(ds) == 20  # the recording went on around the bad messages
    np.testing.assert_array_equal(ds.obs, sim.layout.unpack(vectors)["obs"])


def test_unwritable_output_dir_is_an_error_at_start(rclpy_context, tmp_path: Path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    with pytest.raises(ConfigError, match="output_dir .* is not a writable directory"):
        RecorderNode(context=rclpy_context, parameter_overrides=[Parameter("output_dir", value=str(blocker / "x"))])


def test_parameters_are_validated_when_set(harness, tmp_path: Path):
    h = harness()
    node = h.recorder
    bad = node.set_parameters([Parameter("compression", value="gzip")])[0]
    assert not bad.successful and "compression must be one of" in bad.reason
    (tmp_path / "f.txt").write_text("")
    bad = node.set_parameters([Parameter("output_dir", value=str(tmp_path / "f.txt" / "x"))])[0]
    assert not bad.successful and "not a writable directory" in bad.reason
    assert not node.set_parameters([Parameter("chunk_transitions", value=0)])[0].successful  # descriptor range
    assert not node.set_parameters([Parameter("file_pattern", value="a/{index}")])[0].successful
    assert not node.set_parameters([Parameter("queue_depth", value=5)])[0].successful  # read-only
    ok = node.set_parameters([Parameter("compression", value="lz4"), Parameter("chunk_transitions", value=7)])
    assert all(r.successful for r in ok)
    assert node.recording.config.compression == "lz4" and node.recording.config.chunk_transitions == 7


# ---- the recorder as a process --------------------------------------------------------------


def start_recorder(tmp_path: Path, *params: str) -> subprocess.Popen:
    args = [sys.executable, "-m", "cugro_ros.ros.nodes.recorder", "--ros-args", "-p", f"output_dir:={tmp_path}",
            "-p", "file_pattern:=rec.mcap", *sum((["-p", p] for p in params), [])]
    return subprocess.Popen(args, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


class Feeder(NodeHarness):
    """A source node in the test process, spinning its own executor."""

    def __init__(self, context):
        self.node = Source(context)
        super().__init__(context, self.node)

    def feed(self, spec: TaskSpec, n: int) -> tuple[TaskSimulator, np.ndarray]:
        sim, vectors = rollout(spec, n, seed=5)
        self.spin_until(lambda: self.node.tr_pub.get_subscription_count() > 0, "the recorder's subscription", 15.0)
        self.node.task_pub.publish(common.task_msg(spec))
        time.sleep(0.3)  # the latched task first (the simulator settles after a switch, too)
        for v in vectors:
            self.node.tr_pub.publish(common.transition_msg(sim.layout, v))
        return sim, vectors

    def wait_diag(self, key: str, value: int, timeout: float = 15.0) -> None:
        self.spin_until(lambda: any(d.get(key) == str(value) for _, d in self.node.diagnostics),
                        f"recorder diagnostics {key}={value}", timeout)


@pytest.fixture
def feeder(rclpy_context):
    f = Feeder(rclpy_context)
    yield f
    f.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_finishes_the_open_file(feeder: Feeder, tmp_path: Path, sig):
    proc = start_recorder(tmp_path, "diagnostics_period_s:=0.2")
    try:
        spec = reference_tasks("hopper_vel", 1, horizon=30)[0]
        sim, vectors = feeder.feed(spec, 150)
        feeder.wait_diag("written", 150)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, out
        feeder.spin_until(lambda: len(feeder.node.announcements) == 1, "the announcement", 5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    ds = read_dataset(tmp_path / "rec.mcap")
    np.testing.assert_array_equal(ds.obs, sim.layout.unpack(vectors)["obs"])
    assert feeder.node.announcements[0]["transitions"] == 150


def test_kill_9_then_recover(feeder: Feeder, tmp_path: Path):
    chunk = 40
    proc = start_recorder(tmp_path, "diagnostics_period_s:=0.2", f"chunk_transitions:={chunk}",
                          "flush_period_s:=3600.0")
    try:
        spec = reference_tasks("hopper_vel", 1, horizon=30)[0]
        sim, vectors = feeder.feed(spec, 230)
        feeder.wait_diag("written", 230)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    path = tmp_path / "rec.mcap"
    with pytest.raises(DatasetError, match=r"not a finished MCAP file.*cugro dataset recover"):
        read_dataset(path)
    from cugro_ros.cli import main as cugro

    assert cugro(["dataset", "recover", str(path)]) == 0
    recovered = tmp_path / "rec.recovered.mcap"
    ds = read_dataset(recovered)
    info = dataset_info(recovered)
    tasks = next(c["messages"] for c in info["channels"] if c["topic"] == "/task")
    # Chunks of 40 messages (the task message counts): only the open chunk is lost.
    kept = (230 + tasks) // chunk * chunk - tasks
    assert len(ds) == kept and len(ds) >= 230 - chunk
    np.testing.assert_array_equal(ds.obs, sim.layout.unpack(vectors[:kept])["obs"])
    assert ds.metadata["per_file"][0]["recovered"]
    again = recover_file(tmp_path / "rec.recovered.mcap", tmp_path / "again.mcap")
    assert again.was_finished and again.transitions == kept


# ---- end to end: simulator node -> recorder node -> reader ---------------------------------


class Driver(Node):
    """Acts in the simulator (seeded random actions) and keeps every transition it publishes."""

    def __init__(self, context, seed: int):
        super().__init__("driver", context=context)
        self.rng = np.random.default_rng(seed)
        self.transitions: list[np.ndarray] = []
        self.tasks: list[TaskSpec] = []
        self.budget = 0
        self.action_pub = self.create_publisher(Float64MultiArray, common.ACTION_TOPIC, common.CONTROL_QOS)
        self.create_subscription(Float64MultiArray, common.OBS_TOPIC, self._on_obs, common.OBSERVATION_QOS)
        self.create_subscription(Float64MultiArray, common.TRANSITION_TOPIC,
                                 lambda m: self.transitions.append(common.parse_transition(m)[1]), common.STREAM_QOS)
        self.create_subscription(String, common.TASK_TOPIC, self._on_task, ANNOUNCE_QOS)
        self._unanswered = False
        # Answers an observation held back for want of budget or of a matched `action` reader.
        self.create_timer(0.01, self._act)

    def _on_task(self, msg: String) -> None:
        self.tasks.append(TaskSpec.from_json(msg.data))
        # After a switch the pending observation was the old task's (the simulator publishes the new
        # spec, settles, then observes). The first spec and the first observation are both latched
        # replays and may be taken in either order: keep that observation, as the collector does.
        if len(self.tasks) > 1:
            self._unanswered = False

    def _on_obs(self, msg: Float64MultiArray) -> None:
        self._unanswered = True
        self._act()

    def add_budget(self, n: int) -> None:
        self.budget += n   # an observation that arrived before the budget is answered by the timer

    def _act(self) -> None:
        # Published before the simulator's `action` subscription matched, the action would be lost
        # (volatile) and lockstep would stall: wait for the match, as the collector node does.
        if self.budget > 0 and self._unanswered and self.action_pub.get_subscription_count() > 0:
            self.budget -= 1
            self._unanswered = False
            self.action_pub.publish(common.array_msg(self.rng.uniform(-1.0, 1.0, 3)))


def test_simulator_to_recorder_end_to_end(rclpy_context, tmp_path: Path):
    """A short task sequence from the real simulator node, recorded and read back equal, transition
    for transition, to what the simulator published."""
    from std_srvs.srv import Trigger

    from cugro_ros.ros.nodes.simulator import SimulatorNode

    sim = SimulatorNode(context=rclpy_context, parameter_overrides=[
        Parameter("family", value="hopper_vel"), Parameter("num_tasks", value=2), Parameter("horizon", value=25),
        Parameter("seed", value=11), Parameter("switch_settle_s", value=0.2), Parameter("publish_clock", value=False)])
    recorder = RecorderNode(context=rclpy_context, parameter_overrides=[
        Parameter("output_dir", value=str(tmp_path)), Parameter("file_pattern", value="task{index}.mcap"),
        Parameter("chunk_transitions", value=32)])
    driver = Driver(rclpy_context, seed=4)
    executor = SingleThreadedExecutor(context=rclpy_context)
    for node in (sim, recorder, driver):
        executor.add_node(node)

    def spin_until(condition, what: str, timeout: float = 15.0) -> None:
        helpers.spin_until(executor, condition, what, timeout, describe=lambda: (
            f"recorder {recorder.stats()}; driver: {len(driver.transitions)} transitions, budget {driver.budget}, "
            f"unanswered {driver._unanswered}, action readers {driver.action_pub.get_subscription_count()}; "
            f"simulator phase {sim.loop.phase}"))

    steps = (90, 60)
    try:
        for k, n in enumerate(steps):
            if k:
                client = driver.create_client(Trigger, "simulator/next_task")
                assert client.wait_for_service(timeout_sec=5.0)
                future = client.call_async(Trigger.Request())
                spin_until(future.done, "next_task")
                assert future.result().success, future.result().message
            done = sum(steps[:k])
            spin_until(lambda k=k: len(driver.tasks) > k, f"task {k} announced")
            driver.add_budget(n)
            spin_until(lambda done=done, n=n: len(driver.transitions) == done + n, f"{n} steps of task {k}")
            spin_until(lambda done=done, n=n: recorder.stats()["written"] == done + n, f"task {k} written")
        recorder.finish()
    finally:
        for node in (driver, recorder, sim):
            node.destroy_node()

    published = np.array(driver.transitions)
    at = 0
    for k, n in enumerate(steps):
        ds = read_dataset(tmp_path / f"task{k}.mcap")
        assert ds.spec == driver.tasks[k] and ds.spec.index == k
        layout = TaskSimulator(ds.spec).layout
        f = layout.unpack(published[at:at + n])
        assert len(ds) == n
        np.testing.assert_array_equal(ds.obs, f["obs"])
        np.testing.assert_array_equal(ds.actions, f["action"])
        np.testing.assert_array_equal(ds.rewards, f["reward"])
        np.testing.assert_array_equal(ds.next_obs, f["next_obs"])
        np.testing.assert_array_equal(ds.terminated, f["terminated"].astype(bool))
        np.testing.assert_array_equal(ds.truncated, f["truncated"].astype(bool))
        np.testing.assert_array_equal(ds.episode, f["episode"].astype(np.int64))
        np.testing.assert_array_equal(ds.step, f["step"].astype(np.int64))
        np.testing.assert_array_equal(f["seq"], np.arange(n))  # the simulator restarts seq per task
        at += n


def test_context_shutdown_finishes_the_open_file(tmp_path: Path):
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    h = Harness(context, tmp_path)
    spec = reference_tasks("hopper_vel", 1, horizon=30)[0]
    sim, vectors = rollout(spec, 30, seed=2)
    h.spin_until(lambda: h.source.tr_pub.get_subscription_count() > 0, what="recorder subscription")
    h.publish_task(spec)
    h.spin_until(lambda: h.recorder.recording.current is not None, what="file opened")
    h.publish(sim.layout, vectors, burst=10)
    h.spin_until(lambda: h.recorder.stats()["written"] == 30, what="30 written")
    h.source.destroy_node()  # (its latched task publisher must not outlive the test)
    context.try_shutdown()  # no recorder.destroy_node(): the on_shutdown hook finishes the file
    assert len(read_dataset(tmp_path / "t0.mcap")) == 30
