"""`cugro collect`: train a behavior agent per task in process and save each task's replay stream."""

from __future__ import annotations

import argparse
import sys

NAME = "collect"
HELP = "collect behavior datasets in process: one SAC/TD3 agent trained from scratch per task"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--family", required=True, help="task family (see `cugro tasks`)")
    parser.add_argument("--tasks", type=int, default=3, help="number of tasks (the family's reference list, "
                        "unless --sample-seed)")
    parser.add_argument("--sample-seed", type=int, default=None, help="sample the tasks with this seed instead")
    parser.add_argument("--horizon", type=int, default=200, help="episode horizon")
    parser.add_argument("--profile", default="cpu", help="collection profile: a name (config/collect_<name>.yaml:"
                        " test, demo, cpu, paper) or a YAML path")
    parser.add_argument("--out", required=True, help="output directory: one dataset file per task")
    parser.add_argument("--seed", type=int, default=0, help="base seed (task k uses seed + 100000 k)")
    parser.add_argument("--jobs", type=int, default=1, help="tasks collected in parallel (one process and one "
                        "torch thread each)")
    parser.add_argument("--steps", type=int, default=None, help="override the profile's steps per task")
    parser.add_argument("--warmup-steps", type=int, default=None, help="override the profile's warm-up steps")
    parser.add_argument("--agent", choices=["auto", "sac", "td3"], default=None,
                        help="override the agent (auto: td3 for halfcheetah_vel, sac otherwise)")


def run(args: argparse.Namespace) -> int:
    import torch

    from cugro_ros.core.collect import ConfigError, collect_tasks, load_profile
    from cugro_ros.core.tasks import TaskSpecError, get_family

    torch.set_num_threads(1)
    try:
        family = get_family(args.family)
        if args.sample_seed is None:
            specs = family.reference_tasks(args.tasks, args.horizon)
        else:
            specs = family.sample(args.tasks, args.sample_seed, args.horizon)
        config = load_profile(args.profile).replace(steps=args.steps, warmup_steps=args.warmup_steps,
                                                    agent=args.agent)
    except (ConfigError, TaskSpecError) as exc:
        print(f"cugro collect: {exc}", file=sys.stderr)
        return 2
    print(f"collecting {len(specs)} {family.name} task(s), profile '{config.name}': {config.steps} steps each "
          f"({config.warmup_steps} warm-up), agent {config.agent}, seed {args.seed}, jobs {args.jobs} -> {args.out}",
          file=sys.stderr, flush=True)

    def report(result: dict) -> None:
        print(f"{result['task']}: {result['transitions']} transitions ({result['agent']}), behavior return "
              f"{result['behavior_return']:.1f}, random return {result['random_return']:.1f}, "
              f"{result['wall_time_s']:.0f} s -> {result['path']}", flush=True)

    collect_tasks(specs, config, args.seed, args.out, jobs=args.jobs, on_done=report)
    return 0
