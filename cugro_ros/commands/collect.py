"""`cugro collect`: train a behavior agent per task and save each task's replay stream.

`--transport inprocess` (default) steps a `TaskSimulator` in this process (`--jobs` tasks in
parallel); `--transport ros` starts the colcon-installed `simulator` and `collector` nodes as
subprocesses in a ROS domain of their own and lets them collect the sequence over topics.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import subprocess
import sys
from pathlib import Path

from cugro_ros.commands.arguments import at_least, output_dir

# core.agents.agent_kinds()'s names, spelled out so that building the CLI does not import torch (a test checks)
AGENT_KINDS = ("sac", "td3", "gac", "dqn", "q_learning", "sarsa", "ac", "ppo", "trpo", "pid", "hysteresis")

NAME = "collect"
HELP = "collect behavior datasets in process: one SAC/TD3 agent trained from scratch per task"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--family", help="task family (see `cugro tasks`)")
    source.add_argument("--task-file", metavar="FILE", help="a task file (config/tasks_*.yaml form; its family may "
                        "be defined in it, e.g. any gymnasium env id)")
    parser.add_argument("--tasks", type=int, default=None, help="number of tasks (--family: its reference list, "
                        "unless --sample-seed; default 3. --task-file: its first N; default all)")
    parser.add_argument("--sample-seed", type=at_least(0), default=None, help="--family: sample the tasks with this "
                        "seed instead")
    parser.add_argument("--horizon", type=int, default=None, help="--family: episode horizon (default 200; a task "
                        "file sets its own)")
    parser.add_argument("--profile", default="cpu", help="collection profile: a name (config/collect_<name>.yaml:"
                        " test, demo, cpu, paper) or a YAML path")
    parser.add_argument("--out", type=output_dir, required=True, help="output directory: one dataset file per task")
    parser.add_argument("--seed", type=at_least(0), default=0, help="base seed (task k uses seed + 100000 k)")
    parser.add_argument("--jobs", type=at_least(1), default=1, help="tasks collected in parallel (one process and one "
                        "torch thread each)")
    parser.add_argument("--steps", type=int, default=None, help="override the profile's steps per task")
    parser.add_argument("--warmup-steps", type=int, default=None, help="override the profile's warm-up steps")
    parser.add_argument("--agent", choices=["auto", *AGENT_KINDS], default=None,
                        help="override the agent (auto: td3 for halfcheetah_vel, sac otherwise; gac: the Generative "
                        "Actor Critic; dqn, q_learning, sarsa: discrete actions, the two ends of a 1-D action "
                        "range; ac, ppo, trpo: the thesis's actor-critic agents; pid: the pump-turbine's calibrated "
                        "controller with exploration noise; hysteresis: its two-point controller)")
    parser.add_argument("--transport", choices=["inprocess", "ros"], default="inprocess",
                        help="inprocess: step the env here; ros: run the simulator and collector nodes "
                        "(install/cugro_ros/lib/cugro_ros, source install/setup.bash first) over topics")


def run(args: argparse.Namespace) -> int:
    import torch

    from cugro_ros.core.tasks import TaskSpecError
    from cugro_ros.runs.collect import ConfigError, collect_tasks, load_profile

    torch.set_num_threads(1)
    try:
        specs = task_specs(args)
        config = load_profile(args.profile).replace(steps=args.steps, warmup_steps=args.warmup_steps,
                                                    agent=args.agent)
        for spec in specs:
            config.agent_setup(spec.family)        # an agent made for another family is refused here
    except (ConfigError, TaskSpecError, ValueError) as exc:
        print(f"cugro collect: {exc}", file=sys.stderr)
        return 2
    print(f"collecting {len(specs)} {specs[0].family} task(s), profile '{config.name}': {config.steps} steps each "
          f"({config.warmup_steps} warm-up), agent {config.agent}, seed {args.seed}, {args.transport}"
          f"{f', jobs {args.jobs}' if args.transport == 'inprocess' else ''} -> {args.out}",
          file=sys.stderr, flush=True)
    if args.transport == "ros":
        if args.jobs != 1:
            print("cugro collect: --jobs applies to --transport inprocess only", file=sys.stderr)
            return 2
        return collect_over_ros(args, config, len(specs))

    def report(result: dict) -> None:
        print(f"{result['task']}: {result['transitions']} transitions ({result['agent']}), behavior return "
              f"{result['behavior_return']:.1f}, random return {result['random_return']:.1f}, "
              f"{result['wall_time_s']:.0f} s -> {result['path']}", flush=True)

    collect_tasks(specs, config, args.seed, args.out, jobs=args.jobs, on_done=report)
    return 0


def task_specs(args: argparse.Namespace) -> list:
    """The tasks `--family` or `--task-file` names (TaskSpecError naming the option that does not apply)."""
    from cugro_ros.core.task_sequence import family_sequence, load_task_file
    from cugro_ros.core.tasks import DEFAULT_HORIZON, TaskSpecError, check_int

    if args.family is not None:
        tasks = 3 if args.tasks is None else args.tasks
        horizon = DEFAULT_HORIZON if args.horizon is None else check_int(args.horizon, "--horizon", 1)
        return family_sequence(args.family, tasks, args.sample_seed, horizon)
    for option, value in (("--sample-seed", args.sample_seed), ("--horizon", args.horizon)):
        if value is not None:
            raise TaskSpecError(f"{option} applies to --family; the task file sets its own tasks and horizon")
    specs = load_task_file(args.task_file)
    if args.tasks is not None:
        check_int(args.tasks, "--tasks", 1, len(specs))
        specs = specs[:args.tasks]
    return specs


def _node_executables() -> Path:
    """install/cugro_ros/lib/cugro_ros, found through the ament index (or next to the source tree)."""
    from cugro_ros.ros.node_processes import executable_dir

    directory = executable_dir()
    for name in ("simulator", "collector"):
        if not (directory / name).exists():
            raise FileNotFoundError(f"{directory / name} is missing: build with `bash scripts/setup.sh` "
                                    "(colcon) and source install/setup.bash")
    return directory


def collect_over_ros(args: argparse.Namespace, config, num_tasks: int) -> int:
    """Run the simulator and collector nodes as subprocesses until the collector has done every task."""
    from cugro_ros.ros.env import isolate_ros_env
    from cugro_ros.runs.collect import profile_path

    env = isolate_ros_env()  # loopback discovery and a claimed domain, inherited by both nodes
    try:
        bin_dir = _node_executables()
    except FileNotFoundError as exc:
        print(f"cugro collect: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out).resolve()
    profile = str(profile_path(args.profile).resolve())
    if args.task_file is not None:
        sim_params = {"task_file": str(Path(args.task_file).resolve()), "seed": args.seed}  # max_tasks stops it
    else:
        sim_params = {"family": args.family, "num_tasks": num_tasks, "horizon": args.horizon or 200,
                      "seed": args.seed, "sample_seed": -1 if args.sample_seed is None else args.sample_seed}
    collector_params = {"profile": profile, "steps_per_task": config.steps, "warmup_steps": config.warmup_steps,
                        "agent": config.agent, "seed": args.seed, "output_dir": str(out), "max_tasks": num_tasks,
                        "exit_when_done": True}

    local_setup = bin_dir.parents[2] / "local_setup.bash"  # install/local_setup.bash of a colcon install

    def command(name: str, params: dict) -> list[str]:
        values = [f"{k}:={str(v).lower() if isinstance(v, bool) else v}" for k, v in params.items()]
        argv = [str(bin_dir / name), "--ros-args", *[x for v in values for x in ("-p", v)]]
        if not local_setup.is_file():
            return argv
        # What `ros2 run` relies on: the install's environment (its PYTHONPATH hooks), then exec.
        return ["bash", "-c", f". {shlex.quote(str(local_setup))} && exec {shlex.join(argv)}"]

    print(f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE={env['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
          f": {bin_dir}/simulator + collector", file=sys.stderr, flush=True)
    simulator = subprocess.Popen(command("simulator", sim_params), env=env)
    collector = subprocess.Popen(command("collector", collector_params), env=env)
    try:
        rc = collector.wait()
    except KeyboardInterrupt:
        collector.send_signal(signal.SIGINT)
        rc = collector.wait()
    finally:
        if simulator.poll() is None:
            simulator.send_signal(signal.SIGINT)
        try:
            simulator.wait(timeout=10)
        except subprocess.TimeoutExpired:
            simulator.kill()
            simulator.wait()
    files = sorted(out.glob("*")) if out.is_dir() else []
    print(f"collector exited with {rc}; {len(files)} file(s) in {out}" + "".join(f"\n  {f}" for f in files),
          file=sys.stderr, flush=True)
    return rc
