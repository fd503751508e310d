"""`cugro pipeline`: the continual pipeline end to end, every node a separate process, over ROS topics."""

from __future__ import annotations

import argparse

from cugro_ros.commands.arguments import output_dir

NAME = "pipeline"
HELP = ("run the continual pipeline: simulator, collector, recorder, learner and policy nodes as processes; "
        "collect, record, learn at each switch, hot-reload, evaluate closed loop over topics")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="config/pipeline_default.yaml",
                        help="pipeline profile: a ROS parameter file with sections pipeline, simulator, collector, "
                        "recorder, learner, eval/simulator, eval/policy (default: config/pipeline_default.yaml; "
                        "also: pipeline_quick.yaml, pipeline_test.yaml, or a profile name: default, quick, test)")
    parser.add_argument("--out", type=output_dir, default=None,
                        help="run directory (datasets/, checkpoints/, logs/, results.json, PNGs); default: the "
                        "profile's pipeline.out_dir/<timestamp>. An existing run directory is refused.")
    parser.add_argument("--task-file", metavar="FILE",
                        help="run this task file's tasks instead of the profile's sequence (any family, one defined "
                        "in the file included): both simulators get it (with its own horizon), the collector and "
                        "the learner its number of tasks; the nodes read the edited profile from RUN/params.yaml")
    parser.add_argument("--namespace", default="",
                        help="run every node (and the coordinator) under this ROS namespace, e.g. robot1: "
                        "/robot1/simulator, /robot1/dataset, /robot1/clock, ...; pipelines in different namespaces "
                        "run side by side in one ROS domain without sharing a topic (default: the root)")
    parser.add_argument("--use-sim-time", action="store_true",
                        help="start every node but the simulators with use_sim_time:=true: they follow the "
                        "collection simulator's /clock (recorder log times, learner announcement stamps)")
    parser.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard event files (by default the "
                        "learner's phase losses and the score matrix go to RUN/tensorboard/)")


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import sys
    import time
    from pathlib import Path

    from cugro_ros.ros.env import isolate_ros_env

    env = isolate_ros_env()   # before rclpy: loopback discovery, a ROS domain of our own (children inherit it)

    from cugro_ros.core.parameter_spec import changed_from_defaults, values_from
    from cugro_ros.core.task_sequence import load_task_file
    from cugro_ros.core.tasks import TaskSpecError
    from cugro_ros.ros.coordinator import run_pipeline
    from cugro_ros.ros.undeclared import undeclared_in_profile
    from cugro_ros.runs.pipeline_profile import (
        ConfigError,
        learner_config,
        load_profile,
        resolve_profile,
        with_task_file,
    )
    from cugro_ros.runs.simulator_setup import SimulatorParams, check_params
    from cugro_ros.runs.topology import pipeline_namespace

    try:
        namespace = pipeline_namespace(args.namespace)
    except ValueError as exc:
        print(f"cugro pipeline: --namespace: {exc}", file=sys.stderr)
        return 2
    try:
        profile = load_profile(resolve_profile(args.config))
        if args.task_file:
            profile = with_task_file(profile, args.task_file, len(load_task_file(args.task_file)))
        unknown = undeclared_in_profile(profile)
        if unknown:   # refused before any node starts, every one named (each node would refuse its own)
            raise ConfigError("\n".join(unknown))
        learner_config(profile)   # the learner node would refuse it at start-up: say why before anything starts
        if args.no_tensorboard:
            profile.settings = dataclasses.replace(profile.settings, tensorboard=False)
        sim = values_from(SimulatorParams, profile.params("simulator"), f"{profile.path}: simulator")
        tasks = check_params(sim, changed_from_defaults(sim)).derived   # as the simulator node judges it
    except (ConfigError, TaskSpecError, TypeError) as exc:
        print("\n".join(f"cugro pipeline: {line}" for line in str(exc).splitlines()), file=sys.stderr)
        return 2
    collector = profile.params("collector")
    num_tasks = min(len(tasks), collector.get("max_tasks") or len(tasks))
    run_dir = Path(args.out) if args.out else Path(profile.settings.out_dir) / time.strftime("%Y%m%d-%H%M%S")
    if run_dir.exists() and any(run_dir.iterdir()):
        print(f"cugro pipeline: {run_dir} exists and is not empty: give another --out", file=sys.stderr)
        return 2
    run_dir = run_dir.absolute()
    run_dir.mkdir(parents=True, exist_ok=True)
    method = profile.params("learner").get("method", "cugro")
    print(f"cugro pipeline: profile {profile.path} ({profile.settings.description or profile.name})\n"
          f"  {num_tasks} task(s): " + ", ".join(t.describe() for t in tasks[:num_tasks]) +
          f"\n  method {method}, learner config '{profile.params('learner').get('config', 'cpu')}', "
          f"{profile.settings.eval_episodes} closed-loop episodes per task and row\n"
          f"  run directory {run_dir} (ROS_DOMAIN_ID {env['ROS_DOMAIN_ID']}, discovery on loopback, "
          f"namespace {namespace or '/'}{', sim time' if args.use_sim_time else ''})", flush=True)

    code, written, wall = run_pipeline(profile, run_dir, num_tasks, method, namespace, args.use_sim_time)
    kept = {"datasets": sorted(str(p) for p in (run_dir / "datasets").glob("*.mcap")),
            "checkpoints": sorted(str(p) for p in (run_dir / "checkpoints").glob("task_[0-9][0-9]"))}
    print(f"cugro pipeline: {len(kept['datasets'])} dataset file(s) in {run_dir / 'datasets'}, "
          f"{len(kept['checkpoints'])} checkpoint(s) in {run_dir / 'checkpoints'}")
    for path in written:
        print(f"  wrote {path}")
    print(f"  node logs in {run_dir / 'logs'}; wall time {wall}")
    return code
