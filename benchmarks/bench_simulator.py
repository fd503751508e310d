"""Simulator throughput: lockstep over topics vs. the raw in-process step rates of the same env.

    python benchmarks/bench_simulator.py                       # HalfCheetah, 5 s over topics
    python benchmarks/bench_simulator.py --families halfcheetah_vel hopper_vel --seconds 10

For each family it prints, side by side:
- `env.step/s`: the gymnasium env of `make_env(spec)` (task reward wrapper, time limit) alone;
- `TaskSimulator/s`: `TaskSimulator.step` + `pack` (validation, episode bookkeeping, the
  transition vector), what the node does per step before publishing;
- `lockstep/s`: the `simulator` node (its own process, as `ros2 run` starts it) in lockstep
  against a trivial responder node in this process that answers every observation with a fixed
  action; the rate of observations the responder receives, and its round trip action ->
  next observation (p50 / p99);
- the rate the simulator itself reports on /diagnostics during the measurement.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cugro_ros.ros.env import isolate_ros_env  # noqa: E402

isolate_ros_env(keep_domain=False)  # before rclpy is imported: loopback only, a domain of our own

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from cugro_ros.core.simulation import TaskSimulator  # noqa: E402
from cugro_ros.core.tasks import make_env, reference_tasks  # noqa: E402
from cugro_ros.ros import common  # noqa: E402

INSTALLED = ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros" / "simulator"


def rate_env_step(spec, seconds: float) -> float:
    env = make_env(spec)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(4096, *env.action_space.shape))
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for a in actions[:256]:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        n += 256
    rate = n / (time.perf_counter() - start)
    env.close()
    return rate


def rate_task_simulator(spec, seconds: float) -> float:
    sim = TaskSimulator(spec, seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(256, sim.layout.act_dim))
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for a in actions:
            sim.pack(sim.step(a))
        n += len(actions)
    rate = n / (time.perf_counter() - start)
    sim.close()
    return rate


class Responder(Node):
    """Answers every observation at once with the same valid action; times the round trip."""

    def __init__(self, act_dim: int):
        super().__init__("responder")
        self.action = common.array_msg(np.full(act_dim, 0.1))
        self.pub = self.create_publisher(Float64MultiArray, common.ACTION_TOPIC, common.CONTROL_QOS)
        self.create_subscription(Float64MultiArray, common.OBS_TOPIC, self.on_obs, common.OBSERVATION_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self.on_diag, 10)
        self.count = 0
        self.sent_at: float | None = None
        self.round_trips: list[float] = []
        self.reported: list[float] = []
        self.measuring = False

    def on_obs(self, msg: Float64MultiArray) -> None:
        now = time.perf_counter()
        self.count += 1
        if self.measuring and self.sent_at is not None:
            self.round_trips.append(now - self.sent_at)
        self.sent_at = time.perf_counter()
        self.pub.publish(self.action)

    def on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if self.measuring and status.hardware_id == "simulator" and "steps_per_s" in values:
                self.reported.append(float(values["steps_per_s"]))


def rate_lockstep(family: str, act_dim: int, seconds: float, warmup: float) -> dict[str, float]:
    if INSTALLED.exists():  # what `ros2 run cugro_ros simulator` runs
        command = f". {ROOT / 'install' / 'local_setup.bash'} && exec {INSTALLED}"
    else:
        command = f"exec {sys.executable} -m cugro_ros.ros.nodes.simulator"
    command += f" --ros-args -p family:={family} -p mode:=lockstep --log-level warn"
    env = dict(os.environ, PYTHONPATH=f"{ROOT}:{os.environ.get('PYTHONPATH', '')}")
    proc = subprocess.Popen(["bash", "-c", command], env=env, stdout=subprocess.DEVNULL)
    rclpy.init()
    node = Responder(act_dim)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 30
        while node.count == 0 and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        if node.count == 0:
            raise RuntimeError("the simulator never published an observation")
        end_warmup = time.monotonic() + warmup
        while time.monotonic() < end_warmup:
            executor.spin_once(timeout_sec=0.05)
        node.measuring, start_count, start = True, node.count, time.perf_counter()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        elapsed = time.perf_counter() - start
        rtt = np.asarray(node.round_trips) * 1e3
        return {"rate": (node.count - start_count) / elapsed, "p50": float(np.percentile(rtt, 50)),
                "p99": float(np.percentile(rtt, 99)),
                "reported": float(np.median(node.reported)) if node.reported else float("nan")}
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
        proc.terminate()
        proc.wait(timeout=10)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--families", nargs="+", default=["halfcheetah_vel"])
    parser.add_argument("--seconds", type=float, default=5.0, help="measurement time per figure")
    parser.add_argument("--warmup", type=float, default=1.0, help="seconds of lockstep before measuring")
    args = parser.parse_args()
    print(f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} discovery={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']} "
          f"cpus={os.cpu_count()}; each figure over {args.seconds:g} s")
    rows = []
    for family in args.families:
        spec = reference_tasks(family, 1)[0]
        env_rate = rate_env_step(spec, args.seconds)
        sim_rate = rate_task_simulator(spec, args.seconds)
        act_dim = TaskSimulator(spec).layout.act_dim
        lock = rate_lockstep(family, act_dim, args.seconds, args.warmup)
        rows.append((spec.env_id, env_rate, sim_rate, lock))
        print(f"  measured {spec.env_id}", flush=True)
    header = (f"{'env':15s} {'env.step/s':>11s} {'TaskSimulator/s':>16s} {'lockstep/s':>11s} "
              f"{'lockstep/env':>12s} {'rtt p50 ms':>10s} {'rtt p99 ms':>10s} {'sim reports/s':>13s}")
    print(header)
    for env_id, env_rate, sim_rate, lock in rows:
        print(f"{env_id:15s} {env_rate:11.0f} {sim_rate:16.0f} {lock['rate']:11.0f} "
              f"{lock['rate'] / env_rate:12.2f} {lock['p50']:10.3f} {lock['p99']:10.3f} {lock['reported']:13.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
