"""Collector throughput, updates included: in process vs. over topics with the simulator node.

    python benchmarks/bench_collector.py                                  # halfcheetah_vel (TD3), 3000 steps
    python benchmarks/bench_collector.py --families halfcheetah_vel hopper_vel --steps 4000 --warmup 1000

For each family it collects one task twice with the same seed and the paper's hyperparameters
(profile `cpu`, only the step budget changed) and prints side by side:
- `in process`: `cugro collect` (a `TaskSimulator` stepped in this process);
- `over topics`: `cugro collect --transport ros`: the colcon-installed `simulator` and
  `collector` nodes, each its own process, in lockstep over Fast DDS on loopback;
each as steps/s of the warm-up phase (uniform-random actions, no updates), of the learning
phase (one gradient update per step) and overall; and whether the two datasets are identical.
Baselines measured in the same run: `TaskSimulator.step` alone and the agent's update alone
(one torch thread), the two costs a learning step is made of.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cugro_ros.ros.env import isolate_ros_env  # noqa: E402

isolate_ros_env(keep_domain=False)  # before anything starts rclpy: loopback only, a domain of our own

import numpy as np  # noqa: E402
import torch  # noqa: E402

from cugro_ros.cli import main as cugro_main  # noqa: E402
from cugro_ros.core.agents import ReplayBuffer, make_agent  # noqa: E402
from cugro_ros.core.data.mcap_io import dataset_file_name  # noqa: E402
from cugro_ros.core.simulation import TaskSimulator  # noqa: E402
from cugro_ros.core.tasks import reference_tasks  # noqa: E402
from cugro_ros.runs.collect import load_dataset, load_profile  # noqa: E402


def baseline_rates(spec, profile: str, seconds: float = 3.0) -> tuple[float, float, str]:
    """(TaskSimulator steps/s, agent updates/s, agent kind) on one thread."""
    sim = TaskSimulator(spec, seed=0)
    actions = np.random.default_rng(0).uniform(sim.action_low, sim.action_high, size=(256, sim.layout.act_dim))
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds / 2:
        for a in actions:
            sim.step(a)
        n += len(actions)
    env_rate = n / (time.perf_counter() - start)
    kind, agent_config = load_profile(profile).agent_setup(spec.family)
    agent = make_agent(kind, sim.layout.obs_dim, sim.layout.act_dim, sim.action_low, sim.action_high, agent_config)
    buffer, rng = ReplayBuffer(sim.layout.obs_dim, sim.layout.act_dim), np.random.default_rng(0)
    for _ in range(2000):
        t = sim.step(rng.uniform(sim.action_low, sim.action_high))
        buffer.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, t.truncated, t.episode, t.step)
    sim.close()
    for _ in range(10):
        agent.update(buffer.sample(agent_config.batch_size, rng))
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds / 2:
        agent.update(buffer.sample(agent_config.batch_size, rng))
        n += 1
    return env_rate, n / (time.perf_counter() - start), kind


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--families", nargs="+", default=["halfcheetah_vel"])
    parser.add_argument("--steps", type=int, default=3000, help="steps per run (default 3000)")
    parser.add_argument("--warmup", type=int, default=1000, help="warm-up steps per run (default 1000)")
    parser.add_argument("--profile", default="cpu", help="hyperparameters from this collection profile")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_collector_") as tmp:
        for family in args.families:
            spec = reference_tasks(family, 1)[0]
            env_rate, update_rate, kind = baseline_rates(spec, args.profile)
            common = ["collect", "--family", family, "--tasks", "1", "--profile", args.profile, "--steps",
                      str(args.steps), "--warmup-steps", str(args.warmup), "--seed", str(args.seed)]
            results = {}
            for transport in ("inprocess", "ros"):
                out = pathlib.Path(tmp) / family / transport
                print(f"[bench] {family}: {args.steps} steps {transport} ...", file=sys.stderr, flush=True)
                rc = cugro_main([*common, "--transport", transport, "--out", str(out)])
                if rc != 0:
                    print(f"[bench] {family} {transport}: cugro collect exited {rc}", file=sys.stderr)
                    return rc
                results[transport] = load_dataset(out / dataset_file_name(spec))
            same = all(np.array_equal(getattr(results["inprocess"], f), getattr(results["ros"], f))
                       for f in ("obs", "actions", "rewards", "next_obs", "terminated", "truncated"))
            rows.append((family, kind, env_rate, update_rate, results, same))

    print(f"\ncollector steps/s, updates included ({args.steps} steps, {args.warmup} warm-up, profile "
          f"'{args.profile}' hyperparameters, one torch thread; 2-core machine)")
    header = (f"{'family':16s} {'agent':5s} | {'TaskSimulator':>13s} {'update':>8s} | "
              f"{'warm-up: in proc':>16s} {'topics':>7s} | {'learning: in proc':>17s} {'topics':>7s} | "
              f"{'overall: in proc':>16s} {'topics':>7s} | identical")
    print(header)
    print("-" * len(header))
    for family, kind, env_rate, update_rate, results, same in rows:
        a, b = results["inprocess"].metadata, results["ros"].metadata
        print(f"{family:16s} {kind:5s} | {env_rate:11.0f}/s {update_rate:6.0f}/s | "
              f"{a['warmup_steps_per_s']:16.0f} {b['warmup_steps_per_s']:7.0f} | "
              f"{a['learning_steps_per_s']:17.1f} {b['learning_steps_per_s']:7.1f} | "
              f"{a['steps_per_s']:16.1f} {b['steps_per_s']:7.1f} | {'yes' if same else 'NO'}")
    print("\nTaskSimulator = env steps/s alone; update = agent updates/s alone (batch from the profile); "
          "warm-up = random actions, no updates; learning = one update per step.")
    return 0 if all(r[-1] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
