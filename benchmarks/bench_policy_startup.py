"""Policy node start-up: import time of its module, and process start -> first action received.

    python benchmarks/bench_policy_startup.py                     # 5 repetitions of each, a tiny checkpoint
    python benchmarks/bench_policy_startup.py --repeat 7 --checkpoint runs/ckpt/task_02
    python benchmarks/bench_policy_startup.py --source /tmp/old   # another source tree (a `git archive`)

Two figures, each over `--repeat` fresh processes (median, min, max):

- import: `python -X importtime -c 'import cugro_ros.ros.nodes.policy'`, the module's cumulative
  import time; also the cumulative time of the heavy third-party modules among its imports (those the
  serving path should not need: gymnasium, mujoco, mcap, tqdm, matplotlib, scipy, minari, tensorboard),
  and torch's (which it needs);
- first action: the installed executable (`ros2 run cugro_ros policy`, install/cugro_ros/lib/cugro_ros/
  policy) started with `-p checkpoint:=DIR -p task_index:=0`; this process publishes an observation on
  `observation` as soon as the node subscribes (again every 0.2 s until answered) and waits for the
  first message on `action`. Timed from just before the process is started; "ready" is the node's own
  "policy ready" log line (its wall-clock stamp), after which only discovery and one decision remain.

Without --checkpoint a one-task HalfCheetah-Vel checkpoint is trained for a few steps at the `test`
profile (as the tests make theirs). `--source DIR` puts DIR first on the children's PYTHONPATH, so the
same executable imports another copy of cugro_ros (e.g. `git archive HEAD~1 | tar -x -C /tmp/old`):
both trees measured in one run, interleaved repetition by repetition, see the same machine load.
The ROS domain is the exported ROS_DOMAIN_ID, or one claimed for this run.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")   # as the policy node runs

import argparse  # noqa: E402
import re  # noqa: E402
import signal  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cugro_ros.ros.env import isolate_ros_env  # noqa: E402

isolate_ros_env()   # before rclpy: loopback discovery; the exported ROS_DOMAIN_ID or a claimed one

MODULE = "cugro_ros.ros.nodes.policy"
HEAVY = ("torch", "gymnasium", "mujoco", "mcap", "tqdm", "matplotlib", "scipy", "minari", "tensorboard",
         "torch.utils.tensorboard", "pandas")
READY = re.compile(r"\[(\d+\.\d+)\] \[policy\]: policy ready")
TINY = {"behavior.steps": 5, "state.steps": 5, "critic.steps": 5}


def build_checkpoint(out: Path) -> Path:
    import torch

    from cugro_ros.core.cugro.config import load_config
    from cugro_ros.core.cugro.rollouts import scripted_dataset
    from cugro_ros.core.tasks import reference_tasks
    from cugro_ros.runs.trainer import ContinualTrainer

    torch.set_num_threads(1)
    spec = reference_tasks("halfcheetah_vel", 1, horizon=20)[0]
    ContinualTrainer(load_config("test", TINY), "cugro", out, final=True).run([scripted_dataset(spec, 60)])
    return out / "task_00"


def child_environment(source: str | None) -> dict[str, str]:
    from cugro_ros.ros.node_processes import child_env

    env = child_env()
    if source:
        env["PYTHONPATH"] = f"{source}{os.pathsep}{env.get('PYTHONPATH', '')}"
    return env


def import_times(env: dict[str, str]) -> dict[str, float]:
    """Cumulative import time (s) of MODULE and of the HEAVY modules it pulled in, one fresh process."""
    out = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {MODULE}"], env=env,
                         cwd=tempfile.gettempdir(),
                         capture_output=True, text=True, check=True)
    found: dict[str, float] = {}
    for line in out.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[1].strip().isdigit():
            name = parts[2].strip()
            if name == MODULE or name in HEAVY:
                found[name] = int(parts[1]) * 1e-6
    return found


def first_action(exe: Path, checkpoint: Path, env: dict[str, str], obs: list[float],
                 timeout: float) -> dict[str, float]:
    """Seconds from process start to the node's 'policy ready' line and to the first action received."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from cugro_ros.ros import common

    context = rclpy.Context()
    rclpy.init(context=context)
    probe = Node("startup_probe", context=context)
    received: list[float] = []
    pub = probe.create_publisher(Float64MultiArray, common.OBS_TOPIC, common.OBSERVATION_QOS)
    probe.create_subscription(Float64MultiArray, common.ACTION_TOPIC, lambda m: received.append(time.perf_counter()),
                              common.CONTROL_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    msg = common.array_msg(obs)
    log = tempfile.TemporaryFile(mode="w+")
    wall0, start = time.time(), time.perf_counter()
    proc = subprocess.Popen([str(exe), "--ros-args", "-p", f"checkpoint:={checkpoint}", "-p", "task_index:=0"],
                            env=env, cwd=tempfile.gettempdir(), stdout=log, stderr=subprocess.STDOUT, text=True)
    try:
        last_sent = None
        while not received:
            now = time.perf_counter()
            if proc.poll() is not None or now - start > timeout:
                log.seek(0)
                sys.exit(f"no action within {timeout} s (node exit code {proc.poll()}):\n{log.read()[-3000:]}")
            if pub.get_subscription_count() > 0 and (last_sent is None or now - last_sent > 0.2):
                pub.publish(msg)
                last_sent = now
            executor.spin_once(timeout_sec=0.005)
        first = received[0] - start
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        executor.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
    log.seek(0)
    ready = READY.search(log.read())
    log.close()
    return {"first_action": first, "ready": float(ready.group(1)) - wall0 if ready else float("nan")}


def summary(values: list[float]) -> str:
    return f"median {statistics.median(values):.3f} s (min {min(values):.3f}, max {max(values):.3f}, n={len(values)})"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--checkpoint", default=None, help="serve this task_NN/ checkpoint (default: build a tiny one)")
    parser.add_argument("--source", action="append", default=[],
                        help="also measure this source tree (first on PYTHONPATH); repeatable")
    parser.add_argument("--timeout", type=float, default=60.0)
    args = parser.parse_args()

    from cugro_ros.core.cugro.rollouts import scripted_dataset
    from cugro_ros.core.tasks import reference_tasks
    from cugro_ros.ros.node_processes import executable_dir

    exe = executable_dir() / "policy"
    if not exe.exists():
        sys.exit(f"{exe} is missing: run `. scripts/setup.sh` first")
    tmp = tempfile.TemporaryDirectory(prefix="bench_startup_")
    checkpoint = Path(args.checkpoint).resolve() if args.checkpoint else build_checkpoint(Path(tmp.name) / "ckpt")
    obs = scripted_dataset(reference_tasks("halfcheetah_vel", 1, horizon=20)[0], 1, seed=7).obs[0].tolist()
    trees = {"this tree": None, **{s: s for s in args.source}}
    envs = {name: child_environment(src) for name, src in trees.items()}
    imports: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
    starts: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
    print(f"policy executable {exe}, checkpoint {checkpoint}, ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}", flush=True)
    for k in range(args.repeat):            # interleaved: every tree sees the same load
        for name in trees:
            imports[name].append(import_times(envs[name]))
            starts[name].append(first_action(exe, checkpoint, envs[name], obs, args.timeout))
            print(f"  [{k + 1}/{args.repeat}] {name}: import {imports[name][-1][MODULE]:.3f} s, ready "
                  f"{starts[name][-1]['ready']:.3f} s, first action {starts[name][-1]['first_action']:.3f} s",
                  flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    for name in trees:
        print(f"{name}:")
        print(f"  import {MODULE} (-X importtime, cumulative): {summary([r[MODULE] for r in imports[name]])}")
        for heavy in HEAVY:
            seen = [r[heavy] for r in imports[name] if heavy in r]
            if seen:
                print(f"    of which {heavy}: median {statistics.median(seen):.3f} s "
                      f"({len(seen)}/{len(imports[name])} runs)")
        print(f"  process start -> 'policy ready' logged: {summary([r['ready'] for r in starts[name]])}")
        print(f"  process start -> first action received: {summary([r['first_action'] for r in starts[name]])}")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
