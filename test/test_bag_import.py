"""The alignment rule (core/bridge/transitions.py) and `cugro dataset import` (core/bridge/bag_import.py).

The bag is written by an independent writer, rosbags' rosbag2 Writer (MCAP storage), from standard
messages serialised by rosbags' typestore on robot-style topics: JointState with its joints in shuffled
order, Float64MultiArray commands, Float64 rewards, Bool episode ends, with jittered timestamps, one gap,
one stale source, a missing source, a missing reward and a bad message. The imported arrays must equal
what was written, bit for bit, the counts what the scenario built, and `cugro train` must learn the file.
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import ROOT, subprocess_env
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Bool, Float64, Float64MultiArray

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.bridge.mapping import MappingError, parse_mapping
from cugro_ros.core.bridge.transitions import DROP_REASONS, TransitionAssembler
from cugro_ros.core.data.mcap_io import read_dataset
from cugro_ros.core.tasks import action_bounds

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
JS, IMU, CMD, REWARD, END = ("/arm/joint_states", "/imu/data", "/forward_position_controller/commands",
                             "/task/reward", "/task/episode_end")
MAPPING = {
    "observation": [
        {"topic": JS, "type": "sensor_msgs/msg/JointState", "joints": ["shoulder", "elbow"],
         "fields": ["position", "velocity"]},
        {"topic": IMU, "type": "sensor_msgs/msg/Imu", "fields": ["angular_velocity.z"]},
    ],
    "max_age_s": 0.2,
    "action": {"topic": CMD, "type": "std_msgs/msg/Float64MultiArray", "size": 2},
    "reward": {"topic": REWARD, "type": "std_msgs/msg/Float64"},
    "episode_end": {"topic": END, "type": "std_msgs/msg/Bool", "kind": "terminated"},
    "alignment": {"tolerance_s": 0.05, "max_gap_s": 0.5},
}
TASK = {"family": {"name": "my_arm", "observation_size": 5, "action_low": [-1.0, -1.0], "action_high": [1.0, 1.0]},
        "tasks": [{"params": {}}]}
T0 = 1_700_000_000.0


# ---- messages as rosbags builds them ----------------------------------------------------------------------


def _header(t: float):
    sec = int(t)
    stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id="base_link")


def _joint_state(t: float, values: dict[str, tuple[float, float]], rng: np.random.Generator):
    names = list(values)
    rng.shuffle(names)
    return T["sensor_msgs/msg/JointState"](
        header=_header(t), name=names, position=np.array([values[n][0] for n in names]),
        velocity=np.array([values[n][1] for n in names]), effort=np.zeros(len(names)))


def _imu(t: float, z: float):
    v3 = T["geometry_msgs/msg/Vector3"]
    return T["sensor_msgs/msg/Imu"](
        header=_header(t), orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.zeros(9), angular_velocity=v3(x=0.0, y=0.0, z=z),
        angular_velocity_covariance=np.zeros(9), linear_acceleration=v3(x=0.0, y=0.0, z=9.81),
        linear_acceleration_covariance=np.zeros(9))


def _command(values):
    return T["std_msgs/msg/Float64MultiArray"](layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                                               data=np.asarray(values, dtype=np.float64))


TYPES = {JS: "sensor_msgs/msg/JointState", IMU: "sensor_msgs/msg/Imu", CMD: "std_msgs/msg/Float64MultiArray",
         REWARD: "std_msgs/msg/Float64", END: "std_msgs/msg/Bool", "/chatter": "std_msgs/msg/String"}


@dataclass
class Scenario:
    """What the bag holds and what the import must make of it."""

    messages: list[tuple[float, str, object]] = field(default_factory=list)   # (time, topic, message)
    obs: dict[int, list[float]] = field(default_factory=dict)                  # step -> its observation
    actions: dict[int, list[float]] = field(default_factory=dict)
    rewards: dict[int, float] = field(default_factory=dict)
    terminal_obs: list[float] = field(default_factory=list)

    def add(self, t: float, topic: str, msg) -> None:
        self.messages.append((t, topic, msg))


STEPS = 28
NO_IMU = {0, 19, 20}      # step 0: the IMU has not started (missing); 19, 20: it stalls (stale)
NO_REWARD = {22}
GAP_AFTER = 14            # the action stream pauses 1 s after step 14
TERMINAL = 9
# Kept steps and their episodes: 0 dropped (observation missing); 1..9 end with the episode end at 9;
# 14 dropped (gap), so 13 is truncated; 18 dropped (its next observation is stale), 19 and 20 (stale);
# 22 dropped (no reward), so 21 is an episode of one; 27 dropped (the data ends), 26 truncated.
EPISODES = [list(range(1, 10)), list(range(10, 14)), [15, 16, 17], [21], [23, 24, 25, 26]]
DROPPED = {"observation_missing": 1, "gap": 1, "observation_stale": 2, "next_observation": 1, "reward_missing": 1,
           "end_of_data": 1}


def scenario(seed: int = 7) -> Scenario:
    rng = np.random.default_rng(seed)
    s = Scenario()
    for k in range(STEPS):
        a = T0 + 0.1 * k + (1.0 if k > GAP_AFTER else 0.0) + rng.uniform(-0.004, 0.004)
        joints = {n: (float(rng.normal()), float(rng.normal())) for n in ("shoulder", "elbow", "wrist")}
        s.add(a - 0.02 + rng.uniform(-0.004, 0.004), JS, _joint_state(0.0, joints, rng))
        z = float(rng.normal())
        if k not in NO_IMU:
            s.add(a - 0.01 + rng.uniform(-0.003, 0.003), IMU, _imu(0.0, z))
        if k == 5:   # a bad JointState (NaN on a mapped joint): skipped, the good one before it counts
            s.add(a - 0.007, JS, _joint_state(0.0, {"elbow": (math.nan, 0.0), "shoulder": (0.0, 0.0)}, rng))
        s.obs[k] = [joints["shoulder"][0], joints["elbow"][0], joints["shoulder"][1], joints["elbow"][1], z]
        s.actions[k] = rng.uniform(-1.0, 1.0, 2).tolist()
        s.add(a, CMD, _command(s.actions[k]))
        if k not in NO_REWARD:
            s.rewards[k] = float(rng.normal())
            s.add(a + 0.02 + rng.uniform(-0.004, 0.004), REWARD, T["std_msgs/msg/Float64"](data=s.rewards[k]))
        if k == 4:
            s.add(a + 0.05, END, T["std_msgs/msg/Bool"](data=False))
            s.add(a + 0.051, "/chatter", T["std_msgs/msg/String"](data="an unmapped topic"))
        if k == TERMINAL:   # the robot's state when the episode ends, then the end (twice: the second ends nothing)
            joints = {n: (float(rng.normal()), float(rng.normal())) for n in ("shoulder", "elbow")}
            z = float(rng.normal())
            s.add(a + 0.025, JS, _joint_state(0.0, joints, rng))
            s.add(a + 0.03, IMU, _imu(0.0, z))
            s.terminal_obs = [joints["shoulder"][0], joints["elbow"][0], joints["shoulder"][1], joints["elbow"][1], z]
            s.add(a + 0.035, END, T["std_msgs/msg/Bool"](data=True))
            s.add(a + 0.04, END, T["std_msgs/msg/Bool"](data=True))
    s.messages.sort(key=lambda m: m[0])
    for t, _, msg in s.messages:      # header stamps = log times
        if hasattr(msg, "header"):
            msg.header = _header(t)
    return s


def write_bag(path: Path, s: Scenario, *, skip: tuple[str, ...] = (), types: dict[str, str] | None = None) -> Path:
    types = {**TYPES, **(types or {})}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {topic: writer.add_connection(topic, type_name, typestore=TS)
                       for topic, type_name in types.items() if topic not in skip}
        for t, topic, msg in s.messages:
            if topic in connections:
                writer.write(connections[topic], int(round(t * 1e9)), TS.serialize_cdr(msg, TYPES[topic]))
    return path


def expected(s: Scenario) -> dict[str, np.ndarray]:
    rows = {"obs": [], "actions": [], "rewards": [], "next_obs": [], "terminated": [], "truncated": [],
            "episode": [], "step": []}
    for e, steps in enumerate(EPISODES):
        for i, k in enumerate(steps):
            last = i == len(steps) - 1
            rows["obs"].append(s.obs[k])
            rows["actions"].append(s.actions[k])
            rows["rewards"].append(s.rewards[k])
            rows["next_obs"].append(s.terminal_obs if k == TERMINAL else s.obs[k + 1])
            rows["terminated"].append(k == TERMINAL)
            rows["truncated"].append(last and k != TERMINAL)
            rows["episode"].append(e)
            rows["step"].append(i)
    return {k: np.array(v) for k, v in rows.items()}


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    """The bag, the mapping and task files, and the scenario."""
    root = tmp_path_factory.mktemp("robot")
    s = scenario()
    bag = write_bag(root / "robot_bag", s)
    (root / "mapping.yaml").write_text(yaml.safe_dump(MAPPING))
    (root / "task.yaml").write_text(yaml.safe_dump(TASK))
    return root, bag, s


def _import(root: Path, bag: Path | str, out: Path, capsys, *extra: str) -> tuple[int, str, str]:
    code = cugro_main(["dataset", "import", str(bag), "--mapping", str(root / "mapping.yaml"),
                       "--task-file", str(root / "task.yaml"), "--out", str(out), *extra])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# ---- the import ---------------------------------------------------------------------------------------------


def test_the_imported_dataset_is_what_the_bag_holds(robot, capsys, tmp_path):
    root, bag, s = robot
    out = tmp_path / "arm.mcap"
    code, stdout, stderr = _import(root, bag, out, capsys)
    assert code == 0, stderr
    assert stdout.splitlines()[0] == f"{out}: 21 transitions in 5 episodes of my_arm[0] from {bag}"
    assert f"  read          {JS} 30 messages (1 bad)" in stdout
    assert "  steps         28 actions, 21 kept, 7 dropped (observation_missing 1, observation_stale 2, " \
           "reward_missing 1, next_observation 1, gap 1, end_of_data 1)" in stdout
    assert "  gaps          1 (actions more than 0.5 s apart)" in stdout
    assert "  episode ends  1 ending a step, 1 with no step to end" in stdout
    assert "/chatter" not in stdout

    ds = read_dataset(out)
    want = expected(s)
    for name in ("obs", "actions", "rewards", "next_obs"):
        got = getattr(ds, name)
        assert got.dtype == np.float64 and np.array_equal(got, want[name]), name   # exact: float64 end to end
    for name in ("terminated", "truncated", "episode", "step"):
        assert np.array_equal(getattr(ds, name), want[name]), name
    returns = [sum(s.rewards[k] for k in steps) for steps in EPISODES]
    assert ds.behavior_return == pytest.approx(np.mean(returns), abs=1e-12) and math.isnan(ds.random_return)
    from cugro_ros.core.data.mcap_io import dataset_info

    kept = dataset_info(out)["metadata"]["cugro_dataset"]["user_metadata"]["import"]   # the report, in the file
    assert kept["bag"] == str(bag) and kept["dropped"]["gap"] == 1 and kept["transitions"] == 21
    info = _info(out)
    assert "transitions   21  obs_dim 5  act_dim 2  episodes 5" in info and "random n/a" in info


def _info(path: Path) -> str:
    done = subprocess.run([sys.executable, "-m", "cugro_ros.cli", "dataset", "info", str(path)], cwd=ROOT,
                          env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_report_counts_what_the_scenario_built(robot, tmp_path):
    from cugro_ros.core.bridge.bag_import import import_bag
    from cugro_ros.core.bridge.mapping import load_mapping
    from cugro_ros.core.task_sequence import load_task_file

    root, bag, _ = robot
    spec = load_task_file(root / "task.yaml")[0]
    report = import_bag(bag, load_mapping(root / "mapping.yaml"), spec, tmp_path / "a.mcap", random_return=-3.0)
    assert report["dropped"] == {reason: DROPPED.get(reason, 0) for reason in (*DROP_REASONS, "superseded")}
    assert (report["steps"], report["transitions"], report["episodes"], report["gaps"]) == (28, 21, 5, 1)
    assert report["messages"] == {JS: 30, IMU: 26, CMD: 28, REWARD: 27, END: 3}
    assert report["bad_messages"] == {JS: 1, IMU: 0, CMD: 0, REWARD: 0, END: 0}
    assert sum(report["late_messages"].values()) == 0
    assert (report["episode_ends"], report["episode_ends_unattached"]) == (1, 1)
    assert report["random_return"] == -3.0 and report["actions_outside_bounds"] == 0
    assert read_dataset(tmp_path / "a.mcap").random_return == -3.0


def test_header_time_gives_the_same_transitions_when_stamps_equal_log_times(robot, tmp_path):
    from cugro_ros.core.bridge.bag_import import import_bag
    from cugro_ros.core.task_sequence import load_task_file

    root, bag, s = robot
    spec = load_task_file(root / "task.yaml")[0]
    mapping = parse_mapping({**MAPPING, "time": "header"}, "header.yaml")
    report = import_bag(bag, mapping, spec, tmp_path / "h.mcap")
    assert report["dropped"] == {reason: DROPPED.get(reason, 0) for reason in (*DROP_REASONS, "superseded")}
    assert np.array_equal(read_dataset(tmp_path / "h.mcap").next_obs, expected(s)["next_obs"])


def test_cugro_train_learns_the_imported_dataset(robot, capsys, tmp_path):
    root, bag, _ = robot
    out = tmp_path / "arm.mcap"
    assert _import(root, bag, out, capsys)[0] == 0
    run = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "cugro_ros.cli", "train", str(out), "--config", "test", "--out",
                           str(run), "--quiet", "--no-tensorboard"], cwd=ROOT, env=subprocess_env(),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    checkpoint = run / "task_00"
    assert checkpoint.is_dir() and any(checkpoint.iterdir()), sorted(p.name for p in run.iterdir())
    assert str(checkpoint) in done.stdout
    # replayed onto its topics, as any recorded dataset
    replay = subprocess.run([sys.executable, "-m", "cugro_ros.cli", "replay", str(out), "--fast", "--wait-subscribers",
                             "0"], cwd=ROOT, env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0, replay.stdout[-2000:] + replay.stderr[-2000:]
    assert f"published {len(read_dataset(out)) + 1} messages from 1 file(s)" in replay.stdout + replay.stderr
    # served: the checkpoint acts on one of the bag's observations within the robot's bounds
    from cugro_ros.core.cugro.policy import CuGROPolicy

    policy = CuGROPolicy.from_checkpoint(checkpoint, seed=0)
    data = read_dataset(out)
    action = policy.act(data.obs[0], 0)
    low, high = action_bounds(data.spec)
    assert action.shape == (len(low),) and np.all(np.isfinite(action))
    assert np.all(np.asarray(low) <= action) and np.all(action <= np.asarray(high))


# ---- refusals ------------------------------------------------------------------------------------------------


def test_a_corrupt_or_non_bag_file_is_one_line_naming_it(robot, tmp_path):
    root, bag, _ = robot
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(0).bytes(3000))
    cut = tmp_path / "cut.mcap"
    whole = next(bag.glob("*.mcap")).read_bytes()
    cut.write_bytes(whole[:len(whole) // 2])
    text = tmp_path / "notes.txt"
    text.write_text("not a bag\n")
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    for path in (junk, cut, text, empty, tmp_path / "nothing_here"):
        done = subprocess.run([sys.executable, "-m", "cugro_ros.cli", "dataset", "import", str(path), "--mapping",
                               str(root / "mapping.yaml"), "--task-file", str(root / "task.yaml"), "--out",
                               str(tmp_path / "x.mcap")], cwd=ROOT, env=subprocess_env(), capture_output=True,
                              text=True, timeout=120)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 1 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
        assert lines[0].startswith(f"cugro dataset import: {path}: "), lines
        assert not (tmp_path / "x.mcap").exists()


def test_a_bag_missing_a_mapped_topic_or_with_another_type_is_refused(robot, capsys, tmp_path):
    root, _, s = robot
    no_reward = write_bag(tmp_path / "no_reward", s, skip=(REWARD,))
    code, _, err = _import(root, no_reward, tmp_path / "x.mcap", capsys)
    assert code == 1 and err.count("\n") == 1
    assert err.startswith(f"cugro dataset import: {no_reward}: no topic {REWARD} (std_msgs/msg/Float64) in the bag; "
                          f"it has: "), err
    mapping = yaml.safe_load(yaml.safe_dump(MAPPING))
    mapping["reward"]["type"] = "std_msgs/msg/Float32"
    (tmp_path / "float32.yaml").write_text(yaml.safe_dump(mapping))
    code = cugro_main(["dataset", "import", str(robot[1]), "--mapping", str(tmp_path / "float32.yaml"), "--task-file",
                       str(root / "task.yaml"), "--out", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err
    assert code == 1 and f"{robot[1]}: topic {REWARD} is std_msgs/msg/Float64 in the bag; " \
                          f"{tmp_path / 'float32.yaml'} maps it as std_msgs/msg/Float32" in err, err
    assert not (tmp_path / "x.mcap").exists()


def test_sizes_that_differ_from_the_task_and_a_second_task_are_refused(robot, capsys, tmp_path):
    root, bag, _ = robot
    task = yaml.safe_load(yaml.safe_dump(TASK))
    task["family"]["observation_size"] = 4
    (tmp_path / "task4.yaml").write_text(yaml.safe_dump(task))
    code = cugro_main(["dataset", "import", str(bag), "--mapping", str(root / "mapping.yaml"), "--task-file",
                       str(tmp_path / "task4.yaml"), "--out", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err
    assert code == 1 and "the mapping gives observation/action sizes 5/2; task my_arm[0] has 4/2" in err, err
    task["family"]["observation_size"] = 5
    task["tasks"] = [{"params": {}}, {"params": {}}]
    (tmp_path / "two.yaml").write_text(yaml.safe_dump(task))
    code = cugro_main(["dataset", "import", str(bag), "--mapping", str(root / "mapping.yaml"), "--task-file",
                       str(tmp_path / "two.yaml"), "--out", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err
    assert code == 1 and "has 2 tasks; a bag is imported as one task's dataset" in err, err
    (tmp_path / "exists.mcap").write_bytes(b"")
    code, _, err = _import(root, bag, tmp_path / "exists.mcap", capsys)
    assert code == 1 and "the output file exists" in err, err


# ---- the alignment rule, message by message ---------------------------------------------------------------------


SMALL = {"observation": [{"topic": "/x", "type": "std_msgs/msg/Float64MultiArray", "size": 1}],
         "action": {"topic": "/a", "type": "std_msgs/msg/Float64MultiArray", "size": 1},
         "reward": {"topic": "/r", "type": "std_msgs/msg/Float64"},
         "episode_end": {"topic": "/end", "kind": "terminated"},
         "alignment": {"tolerance_s": 0.05, "max_gap_s": 0.5}}


def _arr(value: float) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.data = [value]
    return msg


def _feed(assembler: TransitionAssembler, events) -> None:
    for t, topic, value in events:
        msg = {"/x": _arr, "/a": _arr, "/r": lambda v: Float64(data=v), "/end": lambda v: Bool(data=v)}[topic](value)
        assembler.feed(topic, msg, t)


def test_the_reward_is_the_first_one_after_the_action_within_the_tolerance():
    a = TransitionAssembler(parse_mapping(SMALL, "small.yaml"))
    _feed(a, [(0.99, "/x", 1.0), (1.0, "/r", 100.0), (1.0, "/a", 0.1), (1.01, "/r", 5.0), (1.02, "/r", 6.0),
              (1.09, "/x", 2.0), (1.1, "/a", 0.2),                          # no reward within 0.05 s: dropped
              (1.19, "/x", 3.0), (1.2, "/r", 7.0), (1.2, "/a", 0.3), (1.21, "/r", 8.0),
              (1.29, "/x", 4.0), (1.3, "/a", 0.4)])                         # the last: no reward, no next step
    counts = a.finish()
    assert [(t.obs[0], t.action[0], t.reward, t.next_obs[0], t.truncated, t.episode) for t in a.transitions] == [
        (1.0, 0.1, 5.0, 2.0, True, 0), (3.0, 0.3, 8.0, 4.0, True, 1)]
    assert counts["dropped"]["reward_missing"] == 2 and counts["episodes"] == 2   # missing reward before end of data


def test_a_reward_function_is_called_with_obs_action_next_obs(tmp_path, monkeypatch):
    (tmp_path / "arm_rewards.py").write_text(
        "import math\n"
        "def progress(obs, action, next_obs):\n    return float(next_obs[0] - obs[0] - action[0])\n"
        "def broken(obs, action, next_obs):\n    return math.nan\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    events = [(0.99, "/x", 1.0), (1.0, "/a", 0.5), (1.09, "/x", 3.0), (1.1, "/a", 0.25), (1.19, "/x", 4.0),
              (1.2, "/a", 0.0)]
    a = TransitionAssembler(parse_mapping({**SMALL, "reward": {"function": "arm_rewards:progress"}}, "fn.yaml"))
    _feed(a, events)
    a.finish()
    assert [t.reward for t in a.transitions] == [1.5, 0.75]
    b = TransitionAssembler(parse_mapping({**SMALL, "reward": {"function": "arm_rewards:broken"}}, "fn.yaml"))
    _feed(b, events)
    assert b.finish()["dropped"]["reward_invalid"] == 2 and not b.transitions
    from cugro_ros.core.bridge.mapping import MappingError

    with pytest.raises(MappingError, match=r"fn.yaml: reward.function 'arm_rewards:nothing': module arm_rewards has no "
                                           r"attribute 'nothing'"):
        TransitionAssembler(parse_mapping({**SMALL, "reward": {"function": "arm_rewards:nothing"}}, "fn.yaml"))


def test_one_reward_message_may_serve_two_steps_and_an_end_with_no_step_to_end_is_counted():
    a = TransitionAssembler(parse_mapping(SMALL, "small.yaml"))
    _feed(a, [(0.99, "/x", 1.0), (1.0, "/a", 0.1), (1.01, "/x", 2.0), (1.02, "/a", 0.2), (1.03, "/r", 9.0),
              (1.04, "/x", 3.0), (1.05, "/a", 0.3), (1.06, "/r", 8.0), (1.07, "/end", True),
              (1.08, "/end", True),                                         # the episode has ended already
              (1.49, "/x", 5.0), (1.5, "/a", 0.5), (1.51, "/r", 1.0), (2.1, "/end", True)])   # 0.6 s > max_gap_s
    counts = a.finish()
    assert [(t.obs[0], t.reward, t.next_obs[0], t.terminated, t.truncated) for t in a.transitions] == [
        (1.0, 9.0, 2.0, False, False), (2.0, 9.0, 3.0, False, False), (3.0, 8.0, 3.0, True, False)]
    assert (counts["episode_ends"], counts["episode_ends_unattached"], counts["episodes"]) == (1, 2, 1)
    assert counts["dropped"]["end_of_data"] == 1


def test_a_command_superseded_before_the_next_state_or_reward_is_dropped_without_a_cut():
    a = TransitionAssembler(parse_mapping(SMALL, "small.yaml"))
    _feed(a, [(0.99, "/x", 1.0), (1.0, "/a", 0.1), (1.001, "/a", 0.15),     # answered twice: the newest counts
              (1.02, "/r", 9.0), (1.03, "/x", 2.0), (1.04, "/a", 0.2), (1.05, "/r", 8.0), (1.06, "/x", 3.0),
              (1.07, "/a", 0.3)])
    counts = a.finish()
    assert [(t.obs[0], t.action[0], t.reward, t.next_obs[0], t.episode) for t in a.transitions] == [
        (1.0, 0.15, 9.0, 2.0, 0), (2.0, 0.2, 8.0, 3.0, 0)]
    assert counts["dropped"]["superseded"] == 1 and counts["episodes"] == 1


def test_an_episode_end_is_a_truncation_unless_its_kind_says_terminated():
    for kind, flags in ((None, (False, True)), ("truncated", (False, True)), ("terminated", (True, False))):
        end = {"topic": "/end"} if kind is None else {"topic": "/end", "kind": kind}
        a = TransitionAssembler(parse_mapping({**SMALL, "episode_end": end}, "small.yaml"))
        _feed(a, [(0.99, "/x", 1.0), (1.0, "/a", 0.1), (1.01, "/r", 9.0), (1.02, "/x", 2.0), (1.03, "/end", True)])
        a.finish()
        assert [(t.terminated, t.truncated) for t in a.transitions] == [flags], kind
    with pytest.raises(MappingError, match=r"episode_end.kind: must be one of \['truncated', 'terminated'\]"):
        parse_mapping({**SMALL, "episode_end": {"topic": "/end", "kind": "done"}}, "small.yaml")


def test_time_header_puts_messages_back_in_stamp_order_and_counts_late_ones():
    from sensor_msgs.msg import JointState

    mapping = parse_mapping({**SMALL, "time": "header", "observation": [
        {"topic": "/js", "type": "sensor_msgs/msg/JointState", "joints": ["j"], "fields": ["position"]}]}, "h.yaml")

    def js(stamp: float, value: float) -> JointState:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp), int(round((stamp % 1) * 1e9))
        msg.name, msg.position = ["j"], [value]
        return msg

    a = TransitionAssembler(mapping)     # holds messages tolerance_s (0.05 s) of receipt time
    a.feed("/js", js(10.0, 1.0), 10.0)
    a.feed("/a", _arr(0.1), 10.01)
    a.feed("/r", Float64(data=5.0), 10.02)
    a.feed("/js", js(10.09, 2.0), 10.13)     # stamped before the next action, received 40 ms after it
    a.feed("/a", _arr(0.2), 10.10)           # (fed in receipt order, out of stamp order)
    a.feed("/r", Float64(data=6.0), 10.14)
    a.feed("/js", js(10.05, 9.0), 10.30)     # stamped 0.25 s before it arrives: late
    a.feed("/js", js(10.19, 3.0), 10.195)
    a.feed("/a", _arr(0.3), 10.20)
    counts = a.finish()
    assert [(t.obs[0], t.reward, t.next_obs[0]) for t in a.transitions] == [(1.0, 5.0, 2.0), (2.0, 6.0, 3.0)]
    assert counts["late_messages"]["/js"] == 1
    with pytest.raises(KeyError, match="/other is not a topic of h.yaml"):
        TransitionAssembler(mapping).feed("/other", Float64(), 0.0)
