"""The learner node over real rclpy/Fast DDS with its worker process: each new task learned once and in
order from announcements and requests, paths from messages confined, training off the executor with
progress and cancellation, parameters refused at set time, a killed learner resuming from its last
checkpoint, and stream mode learning what `cugro replay` publishes."""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from helpers import spin_until, subprocess_env
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from cugro_ros.core.cugro.config import load_config
from cugro_ros.core.cugro.learner import dataset_fingerprint
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.data import read_dataset, write_dataset
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.ros import common
from cugro_ros.ros.nodes.learner import LearnerNode
from cugro_ros.runs.paths import PathRefused, finished_dataset
from cugro_ros.runs.trainer import ContinualTrainer

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL = ROOT / "install"
TINY = ["behavior.steps=5", "state.steps=5", "critic.steps=5"]
HORIZON = 20


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    """Three small finished dataset files (tasks 0, 1, 2) and a bigger one of task 1."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("learner_data") / "datasets"
    root.mkdir()
    specs = reference_tasks("halfcheetah_vel", 3, horizon=HORIZON)
    for spec in specs:
        write_dataset(root / f"task{spec.index}.mcap", scripted_dataset(spec, 60, seed=spec.index))
    write_dataset(root / "task1_big.mcap", scripted_dataset(specs[1], 1200, seed=11))
    return root


def test_dataset_paths_from_messages_are_confined(data_root, tmp_path):
    roots = [str(data_root)]
    path, spec = finished_dataset(str(data_root / "task0.mcap"), roots)
    assert path == (data_root / "task0.mcap").resolve() and spec.index == 0
    assert finished_dataset("task1.mcap", roots)[1].index == 1        # relative: inside the first root
    outside = tmp_path / "outside.mcap"
    shutil.copy(data_root / "task2.mcap", outside)
    link = data_root / "escape.mcap"
    os.symlink(outside, link)
    cut = data_root / "killed_writer.mcap"                           # what a killed writer leaves: no summary
    blob = (data_root / "task2.mcap").read_bytes()
    cut.write_bytes(blob[: len(blob) // 2])
    (data_root / "notes.txt").write_text("not a dataset")
    try:
        cases = {str(data_root / ".." / data_root.name / "task0.mcap"): "dotdot", "task0.mcap/../task1.mcap": "dotdot",
                 str(outside): "outside_root", str(link): "symlink_escape", str(cut): "unfinished",
                 str(data_root / "nope.mcap"): "missing", str(data_root / "notes.txt"): "not_dataset", "": "malformed"}
        for given, reason in cases.items():
            with pytest.raises(PathRefused) as refused:
                finished_dataset(given, roots)
            assert refused.value.reason == reason, (given, str(refused.value))
        with pytest.raises(PathRefused) as refused:
            finished_dataset(str(data_root / "task0.mcap"), [])
        assert refused.value.reason == "no_root"
    finally:
        for p in (link, cut, data_root / "notes.txt"):
            p.unlink()


class Probe(Node):
    def __init__(self, context, ns: str = ""):
        super().__init__("probe", context=context)
        self.dataset_pub = self.create_publisher(String, common.DATASET_TOPIC, common.LATCHED_QOS)
        self.learn_pub = self.create_publisher(String, "learner/learn", 10)
        self.checkpoints: list[dict] = []
        self.progress: list[tuple[float, dict]] = []
        self.create_subscription(String, common.CHECKPOINT_TOPIC, lambda m: self.checkpoints.append(json.loads(m.data)),
                                 common.ANNOUNCEMENT_QOS)
        self.create_subscription(String, "learner/progress",
                                 lambda m: self.progress.append((time.monotonic(), json.loads(m.data))), 50)
        self.cancel = self.create_client(Trigger, "learner/cancel")
        self.get_params = self.create_client(GetParameters, "learner/get_parameters")

    def announce(self, path, listed=()):
        self.dataset_pub.publish(common.json_msg({"path": str(path), "datasets": [str(p) for p in listed]}))


@pytest.fixture
def nodes(rclpy_context):
    made: list[Node] = []
    executor = SingleThreadedExecutor(context=rclpy_context)

    def make(cls, **params):
        node = cls(rclpy_context) if cls is Probe else cls(context=rclpy_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        made.append(node)
        executor.add_node(node)
        return node

    yield make, executor
    executor.shutdown()
    for node in made:
        node.destroy_node()


def test_each_new_task_is_learned_once_in_order_and_announced(nodes, data_root, tmp_path):
    make, executor = nodes
    learner = make(LearnerNode, config="test", config_overrides=TINY, checkpoint_dir=str(tmp_path / "ckpt"),
                   dataset_roots=[str(data_root)], diagnostics_period_s=0.2)
    probe = make(Probe)
    d0, d1, d2 = (data_root / f"task{k}.mcap" for k in range(3))
    probe.announce(d0, [d0])
    spin_until(executor, lambda: len(probe.checkpoints) == 1, "the checkpoint of task 0", 60)
    first = tmp_path / "ckpt" / "task_00" / "manifest.json"
    mtime = first.stat().st_mtime_ns
    probe.announce(d1, [d0, d1])                      # the recorder lists every file so far: d0 is not relearned
    probe.announce(d0, [d0])                          # a repeated announcement of a learned task
    probe.learn_pub.publish(String(data=str(data_root / "task1_big.mcap")))   # task 1 again, from another file
    probe.learn_pub.publish(String(data=json.dumps({"paths": [str(data_root / ".." / "x.mcap")]})))
    probe.learn_pub.publish(String(data="/etc/hostname"))
    probe.learn_pub.publish(String(data=json.dumps({"paths": [str(d2)]})))
    spin_until(executor, lambda: len(probe.checkpoints) == 3, "the checkpoints of tasks 1 and 2", 60)
    assert [c["position"] for c in probe.checkpoints] == [0, 1, 2]
    assert [c["path"] for c in probe.checkpoints] == [str(tmp_path / "ckpt" / f"task_{k:02d}") for k in range(3)]
    assert [c["task_spec"]["index"] for c in probe.checkpoints] == [0, 1, 2]
    assert probe.checkpoints[-1]["dataset_paths"] == [str(d2.resolve())]
    assert first.stat().st_mtime_ns == mtime, "task 0 was trained again"
    manifest = json.loads((tmp_path / "ckpt" / "task_02" / "manifest.json").read_text())
    assert [t["spec"]["index"] for t in manifest["tasks"]] == [0, 1, 2]
    assert manifest["tasks"][1]["fingerprint"] == dataset_fingerprint(read_dataset(d1))
    assert learner.queue.counts["learned"] == 3 and learner.queue.counts["duplicates"] >= 2
    assert learner.queue.refused["dotdot"] == 1 and learner.queue.refused["outside_root"] == 1
    ledger = json.loads((tmp_path / "ckpt" / "learner_state.json").read_text())
    assert [e["position"] for e in ledger["learned"]] == [0, 1, 2] and ledger["pending"] == []
    assert not list((tmp_path / "ckpt").glob("*.partial"))


def test_turning_learn_announced_on_learns_what_was_announced_meanwhile(nodes, data_root, tmp_path):
    make, executor = nodes
    learner = make(LearnerNode, config="test", config_overrides=TINY, checkpoint_dir=str(tmp_path / "ckpt"),
                   dataset_roots=[str(data_root)], learn_announced=False)
    probe = make(Probe)
    d0, d1 = data_root / "task0.mcap", data_root / "task1.mcap"
    probe.announce(d1, [d0, d1])
    spin_until(executor, lambda: learner._last_announcement is not None, "the announcement to arrive")
    executor.spin_once(timeout_sec=0.2)
    assert probe.checkpoints == [] and learner.queue.counts["learned"] == 0
    assert learner.set_parameters([Parameter("learn_announced", value=True)])[0].successful
    spin_until(executor, lambda: len(probe.checkpoints) == 2, "both announced tasks learned", 60)
    assert [c["position"] for c in probe.checkpoints] == [0, 1]


def test_training_runs_off_the_executor_reports_progress_and_can_be_cancelled(nodes, data_root, tmp_path):
    make, executor = nodes
    # behavior/state steps scale with the dataset: task 0 (60 rows) is quick, the big task 1 takes a while.
    long = ["behavior.epochs=80", "state.epochs=2", "critic.steps=5", "log_every=5"]
    learner = make(LearnerNode, config="test", config_overrides=long, checkpoint_dir=str(tmp_path / "ckpt"),
                   dataset_roots=[str(data_root)], progress_period_s=0.2)
    probe = make(Probe)
    probe.announce(data_root / "task0.mcap")
    spin_until(executor, lambda: len(probe.checkpoints) == 1, "the checkpoint of task 0", 60)
    probe.announce(data_root / "task1_big.mcap")
    spin_until(executor, lambda: probe.progress and probe.progress[-1][1].get("phase") == "behavior"
                and probe.progress[-1][1].get("step", 0) > 0, "the behavior phase of task 1", 60)
    # While torch trains in the worker, the executor answers a service call at once and progress flows.
    start = time.monotonic()
    seen = len(probe.progress)
    latencies = []
    for _ in range(5):
        t0 = time.monotonic()
        future = probe.get_params.call_async(GetParameters.Request(names=["method"]))
        spin_until(executor, future.done, "get_parameters", 5)
        latencies.append(time.monotonic() - t0)
        assert future.result().values[0].string_value == "cugro"
    spin_until(executor, lambda: time.monotonic() - start > 1.5, "1.5 s of training")
    window = [p for t, p in probe.progress[seen:] if p.get("state") == "learning"]
    assert len(window) >= 1.5, f"{len(window)} progress messages in 1.5 s"
    assert max(latencies) < 0.5, f"service latency during training {latencies}"
    print(f"while training: get_parameters round trips {[round(x * 1e3, 1) for x in latencies]} ms, "
          f"{len(window)} progress messages in {time.monotonic() - start:.1f} s")
    last = window[-1]
    assert last["phase"] == "behavior" and last["total"] > last["step"] > 0 and last["loss"] is not None
    assert last["eta_s"] is not None and last["task_spec"]["index"] == 1
    future = probe.cancel.call_async(Trigger.Request())
    spin_until(executor, future.done, "the cancel service")
    assert future.result().success
    spin_until(executor, lambda: learner.queue.counts["cancelled"] == 1 and learner.queue.job is None,
               "the cancellation", 20)
    executor.spin_once(timeout_sec=0.2)
    assert [c["position"] for c in probe.checkpoints] == [0], "a cancelled task must not be announced"
    assert not (tmp_path / "ckpt" / "task_01").exists()
    partial = json.loads((tmp_path / "ckpt" / "task_01.partial" / "manifest.json").read_text())
    assert partial["progress"]["phases_done"] == ["replay", "state"]     # kept: a new request resumes it
    future = probe.cancel.call_async(Trigger.Request())
    spin_until(executor, future.done, "the cancel service")
    assert not future.result().success                                 # nothing to cancel now


def test_parameters_are_refused_at_set_time_with_the_reason(nodes, data_root, tmp_path):
    make, executor = nodes
    other = tmp_path / "finetune_run"
    spec = reference_tasks("halfcheetah_vel", 1, horizon=HORIZON)[0]
    ContinualTrainer(load_config("test", {"behavior.steps": 2, "critic.steps": 2}), "finetune", other).run(
        [scripted_dataset(spec, 40)])
    learner = make(LearnerNode, config="test", checkpoint_dir=str(tmp_path / "ckpt"), dataset_roots=[str(data_root)])
    cases = {"method": ("bogus", "unknown method 'bogus'"), "config": ("no_such_profile", "no_such_profile"),
             "config_overrides": (["critic.nope=1"], "critic.nope"), "checkpoint_dir": (str(other), "finetune"),
             "sequence_length": (-1, "")}
    for name, (value, reason) in cases.items():
        result = learner.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert reason in result.reason, (name, result.reason)
    result = learner.set_parameters([Parameter("method", value="multitask")])[0]
    assert not result.successful and "multitask" in result.reason
    assert not learner.set_parameters([Parameter("mode", value="stream")])[0].successful      # read-only
    switch = [Parameter("method", value="finetune"), Parameter("checkpoint_dir", value=str(other))]
    result = learner.set_parameters_atomically(switch)
    assert not result.successful and "different config" in result.reason   # the run used other step counts
    steps = Parameter("config_overrides", value=["behavior.steps=2", "critic.steps=2"])
    assert learner.set_parameters_atomically([*switch, steps]).successful
    assert learner.get_parameter("checkpoint_dir").value == str(other) and len(learner.queue.learned) == 1


def _start_learner(args: list[str], log: pathlib.Path) -> subprocess.Popen:
    exe = INSTALL / "cugro_ros" / "lib" / "cugro_ros" / "learner"
    command = f". {INSTALL / 'local_setup.bash'} && exec {exe} --ros-args " + " ".join(args)
    return subprocess.Popen(["bash", "-c", command], env=subprocess_env(), stdout=open(log, "w"),
                            stderr=subprocess.STDOUT)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.skipif(not (INSTALL / "cugro_ros" / "lib" / "cugro_ros" / "learner").exists(),
                    reason="run scripts/setup.sh (colcon build) first")
def test_a_killed_learner_resumes_from_its_last_checkpoint(rclpy_context, data_root, tmp_path):
    # behavior.epochs sizes task 1's behavior phase: long enough (seconds) that the kill lands inside it
    # on a fast, idle machine too (at 12 epochs the phase took 0.9 s and the task finished before the kill).
    ckpt = tmp_path / "ckpt"
    args = ["-p", "config:=test", "-p", "config_overrides:=\"['behavior.epochs=60','state.steps=5','critic.steps=5',"
            "'log_every=5']\"", "-p", f"checkpoint_dir:={ckpt}", "-p", f"dataset_roots:=\"['{data_root}']\"",
            "-p", "progress_period_s:=0.1"]
    probe = Probe(rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(probe)
    procs = [_start_learner(args, tmp_path / "learner1.log")]
    try:
        probe.announce(data_root / "task0.mcap")
        spin_until(executor, lambda: len(probe.checkpoints) == 1, "the checkpoint of task 0", 90)
        mtime = (ckpt / "task_00" / "manifest.json").stat().st_mtime_ns
        # The worker serves every task: its pid now, so that the kill below follows the progress at once
        # (waiting for diagnostics after it let the phase finish first on a fast CI machine).
        worker = int(_diagnostic_values(probe, executor)["worker_pid"])
        probe.announce(data_root / "task1_big.mcap", [data_root / "task0.mcap", data_root / "task1_big.mcap"])
        spin_until(executor, lambda: probe.progress and probe.progress[-1][1].get("phase") == "behavior"
                    and probe.progress[-1][1].get("step", 0) > 0, "task 1's behavior phase", 60)
        procs[0].send_signal(signal.SIGKILL)                 # bash exec'd the learner: this is the node itself
        procs[0].wait(10)
        deadline = time.monotonic() + 10
        while not _gone(worker) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _gone(worker), "the worker outlived its killed node"
        assert (ckpt / "task_01.partial").is_dir() and not (ckpt / "task_01").exists()
        executor.remove_node(probe)                          # no latched announcement for the new learner:
        probe.destroy_node()                                 # it must find task 1 in its own ledger
        probe = Probe(rclpy_context)
        executor.add_node(probe)
        procs.append(_start_learner(args, tmp_path / "learner2.log"))
        spin_until(executor, lambda: any(c["position"] == 1 for c in probe.checkpoints), "task 1 after the restart",
                    90)
    finally:
        executor.shutdown()
        probe.destroy_node()
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(15)
                except subprocess.TimeoutExpired:
                    proc.kill()
    log = (tmp_path / "learner2.log").read_text()
    assert "resuming task 1 after phase(s) replay, state" in log, log[-2000:]
    assert (ckpt / "task_00" / "manifest.json").stat().st_mtime_ns == mtime, "task 0 was trained again"
    manifest = json.loads((ckpt / "task_01" / "manifest.json").read_text())
    assert [t["spec"]["index"] for t in manifest["tasks"]] == [0, 1]
    assert procs[-1].returncode == 0 and "Traceback" not in log


@pytest.mark.skipif(not (INSTALL / "cugro_ros" / "lib" / "cugro_ros" / "learner").exists(),
                    reason="run scripts/setup.sh (colcon build) first")
def test_ctrl_c_mid_learning_stops_within_two_seconds(rclpy_context, data_root, tmp_path):
    """Ctrl-C as launch delivers it (the group's SIGINT, then launch's own to the node) while the worker
    trains: the node and its worker are gone within 2 s (launch escalates at 5 s), exit 0, no traceback,
    and the task stopped midway is neither announced nor written as finished."""
    from node_process import NodeProcess

    ckpt = tmp_path / "ckpt"
    node = NodeProcess("learner", "-p", "config:=test", "-p", "config_overrides:=\"['behavior.epochs=400',"
                       "'state.steps=5','critic.steps=5','log_every=5']\"", "-p", f"checkpoint_dir:={ckpt}",
                       "-p", f"dataset_roots:=\"['{data_root}']\"", "-p", "progress_period_s:=0.1",
                       cwd=tmp_path, log=tmp_path / "learner.log")
    probe = Probe(rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(probe)
    try:
        worker = int(_diagnostic_values(probe, executor, 60)["worker_pid"] or 0)
        probe.announce(data_root / "task1_big.mcap")
        spin_until(executor, lambda: probe.progress and probe.progress[-1][1].get("phase") == "behavior"
                   and probe.progress[-1][1].get("step", 0) > 0, "the behavior phase", 90)
        start = time.monotonic()
        node.interrupt_like_launch()
        code = node.wait(10)
        seconds = time.monotonic() - start
    finally:
        executor.shutdown()
        probe.destroy_node()
        if node.alive():
            node.kill()
    out = node.output()
    assert code == 0 and "Traceback" not in out, out[-3000:]
    assert seconds < 2.0, f"the learner took {seconds:.2f} s to stop mid-learning"
    assert worker and _gone(worker), "the worker outlived its node"
    assert not (ckpt / "task_00").exists() and probe.checkpoints == []
    print(f"learner stopped mid-learning in {seconds:.2f} s")


def _diagnostic_values(probe: Node, executor, timeout: float = 10.0) -> dict[str, str]:
    from diagnostic_msgs.msg import DiagnosticArray

    got: list[dict[str, str]] = []
    sub = probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got.extend(
        {kv.key: kv.value for kv in s.values} for s in m.status if s.hardware_id == "learner"), 10)
    try:
        spin_until(executor, lambda: bool(got), "learner diagnostics", timeout)
    finally:
        probe.destroy_subscription(sub)
    return got[-1]


def test_stream_mode_learns_what_cugro_replay_publishes(nodes, data_root, tmp_path):
    make, executor = nodes
    learner = make(LearnerNode, config="test", config_overrides=TINY, checkpoint_dir=str(tmp_path / "ckpt"),
                   dataset_roots=[str(data_root)], mode="stream", stream_idle_timeout_s=3.0, learn_announced=False)
    probe = make(Probe)
    files = [str(data_root / "task0.mcap"), str(data_root / "task2.mcap")]
    replay = subprocess.Popen([sys.executable, "-m", "cugro_ros.cli", "replay", "--fast", "--linger", "0.5", *files],
                              env=subprocess_env(PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        spin_until(executor, lambda: len(probe.checkpoints) == 2, "two tasks learned from the replayed stream", 180)
    finally:
        out = replay.communicate(timeout=30)[0]
    assert replay.returncode == 0, out
    streams = sorted((tmp_path / "ckpt" / "streams").glob("*.mcap"))
    assert len(streams) == 2 and learner.queue.counts["streams"] == 2
    manifest = json.loads((tmp_path / "ckpt" / "task_01" / "manifest.json").read_text())
    # The buffered streams hold exactly the replayed transitions: same fingerprints as the source files.
    assert [t["fingerprint"] for t in manifest["tasks"]] == [dataset_fingerprint(read_dataset(f)) for f in files]
    np.testing.assert_array_equal(read_dataset(streams[0]).actions, read_dataset(files[0]).actions)
