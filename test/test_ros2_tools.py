"""The nodes driven with the standard ROS 2 command-line tools, as a user types them: `ros2 run cugro_ros
<exe>` for every executable and Ctrl-C to stop it; a policy served through `ros2 topic pub` (default QoS
observations, a latched task spec as docs/interfaces.md says) and read with `ros2 topic echo --once`;
`ros2 param set` of a valid, an invalid and a read-only value, each checked with `ros2 param get`;
`ros2 service call` of every service a node offers (the set is compared with `ros2 service list`, so a
new service without a call here fails); `ros2 topic hz` of the real-time simulator against its rate_hz.

Each command runs in a subprocess of its own from a fresh working directory, with this session's ROS
domain (test/ros_tools.py); nothing here uses the suite's own clients or profiles.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import time

import pytest
from helpers import tiny_run_dir
from ros_tools import Command, concurrently, requires_ros2, ros2, shell, wait_for_nodes

from cugro_ros.core.tasks import reference_tasks

pytestmark = requires_ros2
NODE_EXECUTABLES = ("simulator", "collector", "recorder", "learner", "policy")
# Executables that need a robot's files to start (docs/your-robot.md runs them: test/test_guides.py).
ROBOT_EXECUTABLES = ("robot_recorder",)
# The services every node has from rclcpp/rclpy (parameters, type descriptions): not the node's own.
STANDARD_SERVICES = re.compile(r"/(describe_parameters|get_parameter_types|get_parameters|list_parameters|"
                               r"set_parameters|set_parameters_atomically|get_type_description)$")
# Each node's own services, all of which a test below calls.
SERVICES = {"simulator": {"/simulator/reset", "/simulator/next_task", "/simulator/pause"},
            "policy": {"/policy/hold"}, "learner": {"/learner/cancel"}, "collector": set(), "recorder": set()}
OBS_DIM, ACT_DIM = 17, 6     # HalfCheetah


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 2-task HalfCheetah-Vel run directory (task_00/, task_01/)."""
    return tiny_run_dir(tmp_path_factory.mktemp("tools_run") / "ckpt")


def own_services(listed: list[str], node: str) -> set[str]:
    """The services of `ros2 service list` that are the node's own."""
    return {s for s in listed if s.startswith(f"/{node}/") and not STANDARD_SERVICES.search(s)}


def call(service: str, srv_type: str, request: str = "{}") -> str:
    done = shell(f"ros2 service call {service} {srv_type} \"{request}\"", timeout=30)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def param_set(node: str, name: str, value: str) -> str:
    done = shell(f"ros2 param set {node} {name} {value}")
    return done.stdout + done.stderr


def param_get(node: str, name: str) -> str:
    return ros2("param", "get", node, name).stdout.strip()


def stop_cleanly(cmd: Command, limit_s: float = 2.0) -> None:
    code, seconds, out = cmd.stop(timeout=15)
    assert code == 0, f"`{cmd.command}` exited {code} on Ctrl-C:\n{out[-3000:]}"
    assert "Traceback" not in out, out[-3000:]
    assert seconds < limit_s, f"`{cmd.command}` took {seconds:.2f} s to stop:\n{out[-2000:]}"


def test_ros2_pkg_and_run_start_every_executable_and_ctrl_c_stops_it(tmp_path):
    listed = ros2("pkg", "executables", "cugro_ros").stdout.split("\n")
    assert sorted(line.split()[1] for line in listed if line.strip()) == \
        sorted([*NODE_EXECUTABLES, *ROBOT_EXECUTABLES, "cugro"])
    usage = ros2("run", "cugro_ros", "cugro", "--help", cwd=tmp_path).stdout
    assert "usage: cugro" in usage and "collect" in usage
    (tmp_path / "fresh").mkdir()
    started = {exe: Command(f"ros2 run cugro_ros {exe}", cwd=tmp_path / "fresh", log=tmp_path / f"{exe}.log")
               for exe in NODE_EXECUTABLES}
    try:
        wait_for_nodes(*(f"/{exe}" for exe in NODE_EXECUTABLES), timeout=60)
        listed = ros2("service", "list").stdout.split()
        for exe, services in SERVICES.items():
            assert own_services(listed, exe) == services, exe
        out = call("/learner/cancel", "std_srvs/srv/Trigger")
        assert "success=False" in out and "no task is being learned" in out, out
    except BaseException:
        for cmd in started.values():
            cmd.kill()
        raise
    for cmd in started.values():      # one at a time: each stop timed alone
        stop_cleanly(cmd)


@pytest.mark.parametrize("exe", ["policy", "learner"])
def test_ctrl_c_at_any_moment_of_start_up_is_a_clean_stop(tmp_path, run_dir, exe):
    """Ctrl-C while the node still imports (rclpy, torch), initialises rclpy, builds itself or loads its
    checkpoint: exit 0, no traceback (it was a KeyboardInterrupt traceback, exit -2, or, inside MuJoCo's
    pybind11 init, `ImportError: initialization failed`). From 0.6 s: before that, `ros2 run` itself and
    setuptools' generated entry script are still importing (a window of about 0.4 s this does not cover)."""
    args = f" --ros-args -p checkpoint:={run_dir}" if exe == "policy" else ""
    for delay in (0.6, 1.0, 1.6, 2.4):
        cmd = Command(f"ros2 run cugro_ros {exe}{args}", cwd=tmp_path, log=tmp_path / f"{exe}_{delay}.log")
        time.sleep(delay)
        code, _, out = cmd.stop(timeout=15)
        assert code == 0 and "Traceback" not in out and "Error" not in out, f"Ctrl-C after {delay} s: {code}\n{out}"


def test_policy_through_ros2_topic_pub_echo_param_and_service(tmp_path, run_dir):
    spec = reference_tasks("halfcheetah_vel", 2, horizon=20)[1]
    policy = Command(f"ros2 run cugro_ros policy --ros-args -p checkpoint:={run_dir}", cwd=tmp_path,
                     log=tmp_path / "policy.log")
    observations = None
    try:
        wait_for_nodes("/policy", timeout=60)
        # The task spec, latched, as docs/interfaces.md says; --keep-alive: --once exits 0.1 s after
        # publishing, which can be before a reliable reader has it.
        message = shlex.quote("{data: '" + spec.to_json() + "'}")    # the JSON's double quotes kept from bash
        task = shell("ros2 topic pub --once --keep-alive 1 --qos-durability transient_local --qos-reliability "
                     f"reliable task std_msgs/msg/String {message}")
        assert task.returncode == 0, task.stdout + task.stderr
        # Observations with ros2 topic pub's own QoS (the default: RELIABLE, VOLATILE), 20 per second.
        obs = ", ".join(f"{0.01 * i:.2f}" for i in range(OBS_DIM))
        observations = Command(f"ros2 topic pub -r 20 observation std_msgs/msg/Float64MultiArray "
                               f"\"{{data: [{obs}]}}\"", cwd=tmp_path, log=tmp_path / "pub.log")
        echo = ros2("topic", "echo", "--once", "action", timeout=20).stdout
        values = [float(v) for v in re.findall(r"^- (\S+)$", echo, flags=re.M)]
        assert len(values) == ACT_DIM and all(-1.0 <= v <= 1.0 for v in values), echo
        assert json.loads(ros2("topic", "echo", "--once", "--field", "data", "policy/active", timeout=30)
                          .stdout.split("\n---")[0].strip().strip("'"))["num_tasks"] == 2

        def seed() -> None:   # a valid value, then an invalid one: refused with the reason; get shows the valid
            assert "Set parameter successful" in param_set("/policy", "seed", "7")
            out = param_set("/policy", "seed", "-3")
            assert "Setting parameter failed" in out and "seed out of range" in out and "value: -3" in out, out
            assert param_get("/policy", "seed") == "Integer value is: 7"

        def damaged_checkpoint() -> None:   # refused in one line naming the file, never "weights_only=False"
            damaged = tmp_path / "damaged"
            shutil.copytree(run_dir / "task_01", damaged)
            (damaged / "critic.pt").write_bytes(b"\x00not a torch file" * 20)
            out = param_set("/policy", "checkpoint", str(damaged))
            assert "Setting parameter failed" in out and str(damaged / "critic.pt") in out, out
            assert "weights_only" not in out and len(out.strip().splitlines()) == 1, out
            assert param_get("/policy", "checkpoint") == f"String value is: {run_dir}"

        def read_only() -> None:
            out = param_set("/policy", "torch_threads", "2")
            assert "Setting parameter failed" in out and "read-only" in out, out

        def hold() -> None:
            out = call("/policy/hold", "std_srvs/srv/SetBool", "{data: true}")
            assert "success=True" in out and "reloads held" in out, out
            out = call("/policy/hold", "std_srvs/srv/SetBool", "{data: false}")
            assert "success=True" in out and "reloads resumed" in out, out

        def in_effect() -> None:    # what each parameter shows is what the node acts on
            out = param_set("/policy", "checkpoint", "''")
            assert "Setting parameter failed" in out and "stays in service" in out, out
            assert param_get("/policy", "checkpoint") == f"String value is: {run_dir}"
            # started with no checkpoint_roots: the checkpoint's run directory is in effect, and shown
            assert param_get("/policy", "checkpoint_roots") == f"String values are: ['{run_dir}']"
            out = param_set("/policy", "task_index", "5")
            assert "Setting parameter failed" in out and "task_index 5 is not learned" in out, out

        concurrently(seed, damaged_checkpoint, read_only, hold, in_effect)
    except BaseException:
        policy.kill()
        raise
    finally:
        if observations is not None:
            observations.stop()
    stop_cleanly(policy)


def test_policy_start_up_refuses_a_head_its_checkpoint_has_not_learned(tmp_path, run_dir):
    """The same check as `ros2 param set` refuses at run time: exit 1, one line, before serving anything."""
    done = shell(f"ros2 run cugro_ros policy --ros-args -p checkpoint:={run_dir} -p task_index:=5", cwd=tmp_path,
                 timeout=60)
    err = [line for line in done.stderr.splitlines() if line.strip() and not line.startswith("[ros2run]")]
    assert done.returncode == 1 and len(err) == 1, done.stdout + done.stderr
    assert "task_index 5 is not learned by" in err[0] and "(it knows tasks 0..1)" in err[0], err[0]


def test_simulator_rate_params_and_services(tmp_path):
    rate = 50.0
    sim = Command(f"ros2 run cugro_ros simulator --ros-args -p mode:=realtime -p rate_hz:={rate}", cwd=tmp_path,
                  log=tmp_path / "simulator.log")
    try:
        wait_for_nodes("/simulator", timeout=60)
        hz = Command("ros2 topic hz observation", cwd=tmp_path, log=tmp_path / "hz.log")
        deadline = time.monotonic() + 30
        while len(re.findall(r"average rate: ([\d.]+)", hz.output())) < 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        hz.stop()
        rates = [float(r) for r in re.findall(r"average rate: ([\d.]+)", hz.output())]
        assert rates, hz.output()
        assert abs(rates[-1] - rate) <= 0.1 * rate, f"ros2 topic hz: {rates} Hz, rate_hz {rate}"

        def seed() -> None:
            assert "Set parameter successful" in param_set("/simulator", "seed", "11")

        def task_index() -> None:   # refused with the reason; get shows the one in effect
            out = param_set("/simulator", "task_index", "9")
            assert "Setting parameter failed" in out and "task_index 9 is outside the task sequence (0..4)" in out, out
            assert param_get("/simulator", "task_index") == "Integer value is: 0"

        def read_only() -> None:
            out = param_set("/simulator", "diagnostics_period_s", "2.0")
            assert "Setting parameter failed" in out and "read-only" in out, out

        concurrently(seed, task_index, read_only)
        # the services, in order: each answer says the state the one before left
        out = call("/simulator/next_task", "std_srvs/srv/Trigger")
        assert "success=True" in out and "task 1" in out, out
        out = call("/simulator/reset", "std_srvs/srv/Trigger")
        assert "success=True" in out and "restarted task 1" in out, out
        assert "success=True" in call("/simulator/pause", "std_srvs/srv/SetBool", "{data: true}")
    except BaseException:
        sim.kill()
        raise
    stop_cleanly(sim)


# A misspelt key per node and the name it was meant to be.
MISSPELT = {"simulator": ("horizn", "horizon", "50"), "collector": ("profle", "profile", "test"),
            "recorder": ("output_dri", "output_dir", "datasets"), "learner": ("checkpoint_dri", "checkpoint_dir", "c"),
            "policy": ("task_indx", "task_index", "0"), "robot_recorder": ("io_mapingg", "io_mapping", "robot.yaml")}


def test_a_misspelt_parameter_is_refused_at_start_up_with_the_name_meant(tmp_path):
    """`--params-file` with a typo (or `-p` with one): the node does not start on its defaults; it exits 1
    with one line naming itself, the file (or -p), the key and the nearest declared name (`ros2 run` adds
    its own "[ros2run]: Process exited with failure" line)."""
    import yaml

    def check(exe: str) -> None:
        wrong, meant, value = MISSPELT[exe]
        params = tmp_path / f"{exe}_typo.yaml"
        params.write_text(yaml.safe_dump({exe: {"ros__parameters": {wrong: value}}}))
        done = shell(f"ros2 run cugro_ros {exe} --ros-args --params-file {params.name} -p sed:=3", cwd=tmp_path)
        err = [line for line in done.stderr.splitlines() if line.strip() and not line.startswith("[ros2run]")]
        code = 2 if exe == "recorder" else 1    # the recorder's code for a refused parameter (docs/datasets.md)
        assert done.returncode == code and len(err) == 1, f"{exe}: exit {done.returncode}\n{done.stdout}{done.stderr}"
        assert err[0].startswith(f"{exe}: invalid ") and f": node /{exe}: " in err[0], err[0]
        assert f"unknown parameter '{wrong}' (from --params-file {params.name}); did you mean '{meant}'?" in err[0]
        assert "unknown parameter 'sed' (from -p); did you mean 'seed'?" in err[0] or \
            exe in ("recorder", "learner", "robot_recorder")

    concurrently(*(lambda exe=exe: check(exe) for exe in MISSPELT))
