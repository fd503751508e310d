"""Policy serving latency: observation published -> action received, next to the in-process decision time.

    python benchmarks/bench_policy_latency.py                       # 2,000 steps at the default config
    python benchmarks/bench_policy_latency.py --checkpoint runs/pipeline/default/<run>/checkpoints

The policy node runs as its own process (the installed executable, as `ros2 run` starts it, with
`-p checkpoint:=DIR -p task_index:=0 -p publish_decision_time:=true`); this process publishes one
HalfCheetah observation at a time on `observation` and waits for the `action` (lockstep, as the
simulator does), 2,000 times after a warm-up. For every step the node also reports its own decision
time (observation callback entered -> action ready) on `~/decision_time`, so the transport's share
(DDS, serialisation, executor wake-ups in both processes) is measured step by step: end to end - the
node's decision. In the same run, in blocks interleaved with the topic steps (so both see the same
machine load), it times `CuGROPolicy.act` on the same observations in this process, with the
node's threading (one torch thread and OMP_NUM_THREADS=1: without the variable a decision took
15-45% longer here, even with torch.set_num_threads(1)).

Without --checkpoint it builds one at the learner config of config/pipeline_default.yaml (the `cpu`
profile's networks and acting: DPM-Solver++(2M), 10 steps, 32 candidates); timing does not depend on
how well it was trained, so it trains for a couple of steps only. Targets (issue 5): the transport
adds under 1 ms at p50; end to end p50 <= 12 ms on this machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")   # as the policy node runs (before numpy/torch load OpenMP)

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cugro_ros.ros.env import isolate_ros_env  # noqa: E402

isolate_ros_env(keep_domain=False)   # before rclpy: loopback discovery, a ROS domain of its own


def build_checkpoint(profile: Path, out: Path) -> Path:
    """A one-task checkpoint with the profile's learner architecture and acting settings."""
    import torch

    from cugro_ros.core.cugro.config import load_config
    from cugro_ros.core.cugro.rollouts import scripted_dataset
    from cugro_ros.core.profiles import parse_overrides
    from cugro_ros.core.tasks import reference_tasks
    from cugro_ros.runs.pipeline_profile import load_profile
    from cugro_ros.runs.trainer import ContinualTrainer

    torch.set_num_threads(1)
    learner = load_profile(profile).params("learner")
    overrides = parse_overrides(learner.get("config_overrides", []), "config_overrides")
    overrides.update({"behavior.steps": 2, "state.steps": 2, "critic.steps": 2,   # timing only
                      "behavior.epochs": None, "state.epochs": None, "critic.epochs": None})
    config = load_config(learner.get("config", "cpu"), overrides)
    spec = reference_tasks("halfcheetah_vel", 1)[0]
    ContinualTrainer(config, learner.get("method", "cugro"), out, final=True).run([scripted_dataset(spec, 600)])
    return out / "task_00"


def percentiles(seconds: list[float]) -> dict[str, float]:
    ms = np.asarray(seconds) * 1e3
    return {"p50_ms": round(float(np.percentile(ms, 50)), 3), "p99_ms": round(float(np.percentile(ms, 99)), 3),
            "mean_ms": round(float(ms.mean()), 3), "max_ms": round(float(ms.max()), 3), "steps": int(ms.size)}


def run(checkpoint: Path, observations: np.ndarray, warmup: int, blocks: int) -> dict[str, dict]:
    """Blocks of steps over topics, each followed by the same steps in process (same load for both)."""
    import rclpy
    import torch
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64, Float64MultiArray

    from cugro_ros.core.cugro.policy import CuGROPolicy
    from cugro_ros.ros import common
    from cugro_ros.ros.node_processes import child_env, executable_dir

    torch.set_num_threads(1)
    local = CuGROPolicy.from_checkpoint(checkpoint)
    exe = executable_dir() / "policy"
    if not exe.exists():
        sys.exit(f"{exe} is missing: run `bash scripts/setup.sh` first")
    node_proc = subprocess.Popen([str(exe), "--ros-args", "-p", f"checkpoint:={checkpoint}", "-p", "task_index:=0",
                                  "-p", "publish_decision_time:=true"], env=child_env(),
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    rclpy.init()
    probe = Node("latency_probe")
    actions: list[float] = []      # perf_counter when each action arrived
    decisions: list[float] = []    # the node's decision time (ms) of each action
    pub = probe.create_publisher(Float64MultiArray, common.OBS_TOPIC, common.OBSERVATION_QOS)
    probe.create_subscription(Float64MultiArray, common.ACTION_TOPIC, lambda m: actions.append(time.perf_counter()),
                              common.CONTROL_QOS)
    probe.create_subscription(Float64, "policy/decision_time", lambda m: decisions.append(m.data), 100)
    executor = SingleThreadedExecutor()
    executor.add_node(probe)
    msg = common.array_msg(observations[0])
    e2e, node, direct = [], [], []
    try:
        deadline = time.monotonic() + 60
        while (pub.get_subscription_count() == 0 or probe.count_publishers(common.ACTION_TOPIC) == 0
               or probe.count_publishers("policy/decision_time") == 0) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if node_proc.poll() is not None:
                sys.exit(f"the policy node exited: {node_proc.stderr.read()[-2000:]}")
        time.sleep(1.0)   # let discovery settle
        executor.spin_once(timeout_sec=0.1)

        def over_topics(obs: np.ndarray) -> tuple[float, float]:
            msg.data = obs.tolist()
            n = len(actions)
            start = time.perf_counter()
            pub.publish(msg)
            while len(actions) == n or len(decisions) == n:
                executor.spin_once(timeout_sec=1.0)
                if time.perf_counter() - start > 5.0:
                    sys.exit("no action within 5 s")
            return actions[n] - start, decisions[n] * 1e-3

        for obs in observations[:warmup]:
            over_topics(obs)
            local.act(obs, 0)
        for block in np.array_split(observations, blocks):
            for obs in block:
                total, decided = over_topics(obs)
                e2e.append(total)
                node.append(decided)
            for obs in block:
                start = time.perf_counter()
                local.act(obs, 0)
                direct.append(time.perf_counter() - start)
    finally:
        executor.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown()
        node_proc.send_signal(signal.SIGINT)
        try:
            node_proc.wait(15)
        except subprocess.TimeoutExpired:
            node_proc.kill()
    e2e_a, node_a = np.array(e2e), np.array(node)
    return {"over_topics": percentiles(e2e), "node_decision": percentiles(node), "in_process": percentiles(direct),
            "transport": percentiles(list(e2e_a - node_a))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=100)
    parser.add_argument("--blocks", type=int, default=10, help="alternate topic/in-process timing in this many blocks")
    parser.add_argument("--profile", default=str(ROOT / "config" / "pipeline_default.yaml"),
                        help="pipeline profile whose learner config the built checkpoint uses")
    parser.add_argument("--checkpoint", default=None, help="serve this checkpoint (a task_NN/ or a run directory)")
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args()

    from cugro_ros.core.cugro.rollouts import scripted_dataset
    from cugro_ros.core.tasks import reference_tasks
    from cugro_ros.runs.trainer import latest_checkpoint

    tmp = tempfile.TemporaryDirectory(prefix="bench_policy_")
    if args.checkpoint:
        checkpoint = latest_checkpoint(args.checkpoint).resolve()
    else:
        print(f"building a checkpoint with the learner config of {args.profile} ...", flush=True)
        checkpoint = build_checkpoint(Path(args.profile), Path(tmp.name) / "ckpt")
    manifest = json.loads((checkpoint / "manifest.json").read_text())
    acting = manifest["config"]["acting"]
    spec = reference_tasks("halfcheetah_vel", 1)[0]
    observations = scripted_dataset(spec, args.steps, seed=7).obs
    print(f"checkpoint {checkpoint}: acting {acting['solver']} x {acting['steps']} steps, {acting['num_candidates']} "
          f"candidates, behavior widths {manifest['config']['behavior']['net']['widths']}", flush=True)

    r = run(checkpoint, observations, args.warmup, args.blocks)
    e2e, node, direct, transport = r["over_topics"], r["node_decision"], r["in_process"], r["transport"]
    print(f"{e2e['steps']} steps, {args.blocks} interleaved blocks (load average {os.getloadavg()[0]:.2f}):")
    print(f"  observation published -> action received (policy node process): p50 {e2e['p50_ms']:.2f} ms, "
          f"p99 {e2e['p99_ms']:.2f} ms   (target: p50 <= 12 ms)")
    print(f"  the node's decision, same steps (callback -> action ready):       p50 {node['p50_ms']:.2f} ms, "
          f"p99 {node['p99_ms']:.2f} ms")
    print(f"  transport per step (end to end - the node's decision):          p50 {transport['p50_ms']:.2f} ms, "
          f"p99 {transport['p99_ms']:.2f} ms   (target: p50 < 1 ms)")
    print(f"  in-process CuGROPolicy.act, same observations, this process:     p50 {direct['p50_ms']:.2f} ms, "
          f"p99 {direct['p99_ms']:.2f} ms")
    result = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              "load_average": os.getloadavg(), "checkpoint": str(checkpoint), "acting": acting, **r}
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
