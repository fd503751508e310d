"""`cugro pipeline` at the `test` profile: every node a separate process from the colcon install, over
Fast DDS on loopback. One dataset and one checkpoint per task, the policy node serving the newest
checkpoint after each switch, a score matrix of the right shape with finite values, closed-loop
scores over topics that agree with in-process `cugro evaluate` of the same checkpoints (and equal an
in-process replay of the same decisions), and Ctrl-C stopping every node with the files kept."""

from __future__ import annotations

import json
import math
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from helpers import subprocess_env

from cugro_ros.core.cugro.learner import dataset_fingerprint
from cugro_ros.core.data import read_dataset
from cugro_ros.runs.pipeline_profile import load_profile

ROOT = pathlib.Path(__file__).resolve().parents[1]
PROFILE = ROOT / "config" / "pipeline_test.yaml"
pytestmark = pytest.mark.skipif(not (ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros" / "learner").exists(),
                                reason="run scripts/setup.sh (colcon build) first")


def _env() -> dict[str, str]:
    return subprocess_env(PYTHONPATH=str(ROOT))   # the domain id comes from conftest


def _command(out: pathlib.Path) -> list[str]:
    return [sys.executable, "-m", "cugro_ros.cli", "pipeline", "--config", str(PROFILE), "--out", str(out)]


def _processes_mentioning(text: str) -> list[str]:
    found = []
    for proc in pathlib.Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if text in cmdline:
                found.append(f"{proc.name}: {cmdline[:160]}")
    return found


@pytest.fixture(scope="module")
def pipeline_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipeline") / "run"
    start = time.monotonic()
    result = subprocess.run(_command(out), cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=400)
    return out, result, time.monotonic() - start


def test_end_to_end_one_dataset_and_checkpoint_per_task_newest_served_matrix_filled(pipeline_run):
    out, result, wall = pipeline_run
    assert result.returncode == 0, f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    num_tasks = load_profile(PROFILE).params("simulator")["num_tasks"]
    # One finished dataset per task, recorded by the recorder node (its returns from the collector's report).
    files = sorted((out / "datasets").glob("*.mcap"))
    assert len(files) == num_tasks
    datasets = [read_dataset(f) for f in files]
    assert [d.spec.index for d in datasets] == list(range(num_tasks))
    assert all(len(d) == 240 and math.isfinite(d.behavior_return) and math.isfinite(d.random_return)
               for d in datasets)
    # One complete checkpoint per task, each learned from exactly that file.
    ckpts = sorted(p.name for p in (out / "checkpoints").iterdir() if p.name.startswith("task_"))
    assert ckpts == [f"task_{k:02d}" for k in range(num_tasks)]
    manifest = json.loads((out / "checkpoints" / ckpts[-1] / "manifest.json").read_text())
    assert [t["fingerprint"] for t in manifest["tasks"]] == [dataset_fingerprint(d) for d in datasets]
    doc = json.loads((out / "results.json").read_text())
    pipe, method = doc["pipeline"], doc["methods"]["cugro"]
    assert pipe["complete"] and pipe["transport"].startswith("ros2")
    # The policy node loaded each checkpoint as it was announced, in order, and served row i with checkpoint i.
    paths = [str(out / "checkpoints" / c) for c in ckpts]
    assert [s["checkpoint"] for s in pipe["policy_switches"]] == paths
    assert all(s["source"] == "announcement" for s in pipe["policy_switches"])
    for i in range(num_tasks):
        row = method["closed_loop"][str(i)]
        assert row["checkpoint"] == row["policy_checkpoint"] == paths[i]
    # The matrix: row i holds tasks 0..i, finite; nothing above the diagonal.
    for key in ("returns", "scores"):
        m = method[key]
        assert len(m) == num_tasks and all(len(r) == num_tasks for r in m)
        for i in range(num_tasks):
            assert all(v is not None and math.isfinite(v) for v in m[i][:i + 1]), (key, m)
            assert all(v is None for v in m[i][i + 1:]), (key, m)
    assert math.isfinite(method["final_average"])
    assert (out / "scores_cugro.png").stat().st_size > 0 and (out / "final_scores.png").stat().st_size > 0
    # TensorBoard: the score matrix one row per step, and the learner's phase losses, as the run went
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    for j in range(num_tasks):
        got = {e.step: e.value for e in events.Scalars(f"eval/task_{j:02d}/score")}
        assert got == pytest.approx({i: method["scores"][i][j] for i in range(j, num_tasks)}, abs=1e-6), (j, got)
    learner = EventAccumulator(str(out / "checkpoints" / "tensorboard"))    # written by the learner's worker
    learner.Reload()
    learned = set(learner.Tags()["scalars"])
    assert {f"task_{k:02d}/critic/loss" for k in range(num_tasks)} <= learned, learned
    assert result.stdout.count("after \\ on") == num_tasks            # the matrix printed as it grew
    for log in (out / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(), log
    assert not _processes_mentioning(str(out)), "nodes left running"
    print(f"pipeline wall time at the test profile: {wall:.1f} s")


def test_closed_loop_scores_agree_with_in_process_evaluation(pipeline_run, tmp_path):
    """Same checkpoints, same episode seeds: `cugro evaluate` (batched, in process) agrees within noise, and
    an in-process replay of the node's decisions (sequential, same acting seeds) gives the same returns."""
    import torch

    from cugro_ros.cli import main as cugro
    from cugro_ros.core.cugro.policy import CuGROPolicy
    from cugro_ros.core.simulation import TaskSimulator

    torch.set_num_threads(1)
    out, result, _ = pipeline_run
    assert result.returncode == 0
    doc = json.loads((out / "results.json").read_text())
    episodes, seed = doc["evaluation"]["episodes"], doc["evaluation"]["seed"]
    policy_seed = load_profile(PROFILE).params("policy")["seed"]
    closed = doc["methods"]["cugro"]["episode_returns"]
    for i, ckpt in enumerate(doc["methods"]["cugro"]["checkpoints"]):
        assert cugro(["evaluate", ckpt, "--episodes", str(episodes), "--seed", str(seed),
                      "--json", str(tmp_path / f"eval{i}.json")]) == 0
        inproc = json.loads((tmp_path / f"eval{i}.json").read_text())["episode_returns"]
        policy = CuGROPolicy.from_checkpoint(ckpt)
        for k in range(i + 1):
            topics, local = np.array(closed[str(i)][k]), np.array(inproc[k])
            noise = math.sqrt((topics.var(ddof=1) + local.var(ddof=1)) / episodes)
            assert abs(topics.mean() - local.mean()) <= 4 * noise + 1e-6, (i, k, topics, local)
            # The node reseeds at each task message and acts on one observation at a time: replay that.
            policy.reseed(policy_seed, k)
            sim = TaskSimulator(policy.tasks[k], seed=seed)
            replayed = []
            while len(replayed) < episodes:
                t = sim.step(policy.act(sim.obs, k))
                if t.done:
                    replayed.append(t.episode_return)
            np.testing.assert_allclose(topics, replayed, rtol=1e-9, atol=1e-9)


def test_ctrl_c_stops_every_node_and_keeps_the_finished_files(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(_command(out), cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    lines = []
    try:
        deadline = time.monotonic() + 240
        for line in proc.stdout:       # interrupt once the first dataset is finished and announced
            lines.append(line)
            if "dataset of task 0" in line or time.monotonic() > deadline:
                break
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = "".join(lines) + rest
    assert proc.returncode == 130, text[-3000:]
    assert "stopping (finished datasets and checkpoints are kept)" in text
    files = sorted((out / "datasets").glob("*.mcap"))
    assert files, text[-2000:]
    for f in files:                    # every file is finished: the recorder stopped cleanly
        assert len(read_dataset(f)) > 0
    for ckpt in (out / "checkpoints").glob("task_[0-9][0-9]"):
        assert (ckpt / "manifest.json").is_file()
    assert not _processes_mentioning(str(out)), "nodes left running after Ctrl-C"
    for log in (out / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(), log


@pytest.mark.parametrize("namespace,sim_time", [("", False), ("robot1", True), ("/fleet/robot_2/", False)])
def test_the_launch_file_and_the_coordinator_start_the_same_nodes_from_the_one_table(tmp_path, namespace, sim_time):
    import yaml

    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    from node_process import ROOT as REPO
    from node_process import launch_file_nodes, ros_args_of_launch_node

    from cugro_ros.ros.coordinator import node_processes
    from cugro_ros.runs.pipeline_profile import load_profile
    from cugro_ros.runs.topology import NODES

    params = REPO / "config" / "pipeline_test.yaml"
    launched = launch_file_nodes(REPO / "launch" / "continual.launch.py", params_file=str(params),
                                 namespace=namespace, use_sim_time=str(sim_time).lower())
    ns = "/" + namespace.strip("/") if namespace else ""
    assert [(n["executable"], n["name"], n.get("namespace") or "") for n in launched] == \
        [(n.executable, n.name, ns + (f"/{n.namespace}" if n.namespace else "")) for n in NODES]
    procs = node_processes(load_profile(params), tmp_path, namespace, sim_time)

    def pairs(args: list[str]) -> set[tuple[str, str]]:
        return {(args[i], args[i + 1]) for i in range(len(args) - 1) if args[i] in ("-r", "-p")}

    def params_file(args: list[str]) -> dict:
        return yaml.safe_load(pathlib.Path(args[args.index("--params-file") + 1]).read_text())

    for spec, n in zip(NODES, launched, strict=True):
        # the coordinator passes what launch passes (the node name aside: the executable's default is
        # the same), plus this run's directories; the parameter files say the same
        launch_args, got = ros_args_of_launch_node(n), procs[spec.key].args
        expected = pairs(launch_args) - {("-r", f"__node:={spec.name}")}
        assert expected <= pairs(got), (spec.key, expected - pairs(got))
        assert {p for p, _ in spec.run_dir_params} == \
            {v.split(":=")[0] for k, v in pairs(got) - expected if k == "-p"}
        assert params_file(launch_args) == params_file(got)
        assert ("-p", "use_sim_time:=true") in pairs(got) if sim_time and not spec.publishes_clock \
            else all("use_sim_time" not in a for a in got)
        if ns:   # the sections are where a node under the namespace looks them up; the ROS-wide topics moved too
            section = params_file(got)
            for token in ns.strip("/").split("/") + list(spec.section):
                section = section[token]
            assert section["ros__parameters"] == load_profile(params).params(spec.key)
            assert {("-r", f"/clock:={ns}/clock"), ("-r", f"/diagnostics:={ns}/diagnostics")} <= pairs(got)
        else:
            assert params_file(got) == yaml.safe_load(params.read_text())


def test_a_namespace_ros_would_refuse_is_refused_before_anything_starts(tmp_path):
    result = subprocess.run([*_command(tmp_path / "run"), "--namespace", "robot-1"], cwd=ROOT, env=_env(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "not a valid ROS name token" in result.stderr, result.stderr
    assert not (tmp_path / "run").exists()


def test_two_namespaced_pipelines_share_a_domain_without_crosstalk(tmp_path, rclpy_context):
    """Two `cugro pipeline --namespace` runs at once in this session's one ROS domain (the second with sim time):
    each learns and evaluates its own data only, and a graph observer in the root namespace sees no topic
    outside the two namespaces (the ROS-wide /clock and /diagnostics moved in as well)."""
    import rclpy
    from mcap.reader import make_reader
    from rclpy.executors import SingleThreadedExecutor

    runs = {"robot1": tmp_path / "r1", "robot2": tmp_path / "r2"}
    procs = {ns: subprocess.Popen([*_command(out), "--namespace", ns] + (["--use-sim-time"] if ns == "robot2" else []),
                                  cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for ns, out in runs.items()}
    observer = rclpy.create_node("observer", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(observer)
    seen: set[str] = set()
    try:
        deadline = time.monotonic() + 600
        while any(p.poll() is None for p in procs.values()) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.2)
            seen |= {name for name, _ in observer.get_topic_names_and_types()}
        outputs = {ns: p.communicate(timeout=30)[0] for ns, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        executor.shutdown()
        observer.destroy_node()
    for ns, out in runs.items():
        assert procs[ns].returncode == 0, outputs[ns][-3000:]
        doc = json.loads((out / "results.json").read_text())
        assert doc["pipeline"]["complete"] and doc["pipeline"]["namespace"] == f"/{ns}"
        files = sorted((out / "datasets").glob("*.mcap"))
        assert len(files) == 2 and all(len(read_dataset(f)) == 240 for f in files)   # no transition of the other
        manifest = json.loads((out / "checkpoints" / "task_01" / "manifest.json").read_text())
        assert [t["fingerprint"] for t in manifest["tasks"]] == [dataset_fingerprint(read_dataset(f)) for f in files]
        assert all(s["checkpoint"].startswith(str(out)) for s in doc["pipeline"]["policy_switches"])
        with open(files[0], "rb") as f:
            topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
        assert topics == {f"/{ns}/task", f"/{ns}/transition"}, topics
    with open(sorted((runs["robot2"] / "datasets").glob("*.mcap"))[-1], "rb") as f:   # sim time: the recording's
        stamps = [m.log_time for _, _, m in make_reader(f).iter_messages()]              # clock is the simulator's
    assert max(stamps) < 60 * 10**9 and stamps == sorted(stamps), stamps[-5:]
    shared = {"/rosout", "/parameter_events"}
    assert {"/robot1/clock", "/robot2/clock", "/robot1/diagnostics", "/robot2/transition"} <= seen, sorted(seen)
    assert all(t in shared or t.startswith(("/robot1/", "/robot2/")) for t in seen), sorted(seen)


def test_the_table_stops_producers_first_and_starts_the_collector_last():
    from cugro_ros.runs.topology import NODES, stop_groups

    assert [[n.key for n in g] for g in stop_groups()] == [["simulator", "collector"], ["recorder"],
                                                           ["learner", "policy", "eval_simulator"]]
    assert [n.key for n in NODES if n.starts_last] == ["collector"]
    assert len({n.key for n in NODES}) == len(NODES)


def test_a_misspelt_key_in_a_profile_is_refused_before_anything_starts(tmp_path):
    """Every node section's keys are the node's parameters: a typo is named (file, section, key, the name
    meant) and nothing starts, instead of a run on the default it would have replaced."""
    import yaml

    profile = yaml.safe_load(PROFILE.read_text())
    profile["simulator"]["ros__parameters"]["horizn"] = 50
    profile["eval"]["policy"]["ros__parameters"]["checkpont"] = "x"
    bad = tmp_path / "typo.yaml"
    bad.write_text(yaml.safe_dump(profile))
    command = [*_command(tmp_path / "run")]
    command[command.index(str(PROFILE))] = str(bad)
    result = subprocess.run(command, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        f"cugro pipeline: {bad}: eval/policy: unknown parameter 'checkpont' (node policy); did you mean 'checkpoint'?",
        f"cugro pipeline: {bad}: simulator: unknown parameter 'horizn' (node simulator); did you mean 'horizon'?"]
    assert not (tmp_path / "run").exists()
