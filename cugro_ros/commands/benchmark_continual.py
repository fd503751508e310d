"""`cugro benchmark-continual`: every method on the same task sequence; results JSON, plots, table."""

from __future__ import annotations

import argparse

from cugro_ros.commands.train import add_common_config_arguments, load_config_from_args

NAME = "benchmark-continual"
HELP = ("collect (or reuse) datasets of a task family and run every method on the same sequence: "
        "results.json, score plots and a table")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--family", default="halfcheetah_vel", help="task family (default: halfcheetah_vel)")
    parser.add_argument("--tasks", type=int, default=4, help="number of tasks (the family's reference list)")
    parser.add_argument("--methods", default="cugro,oracle,finetune,noise,multitask",
                        help="comma-separated: cugro, no_distill, noise, oracle, finetune, multitask")
    parser.add_argument("--out", required=True, help="benchmark directory (re-running resumes)")
    parser.add_argument("--datasets", default=None, help="reuse the datasets in this directory instead of collecting")
    parser.add_argument("--collect-profile", default="cpu", help="collection profile when collecting (default: cpu)")
    parser.add_argument("--collect-jobs", type=int, default=1, help="parallel collection processes (default: 1)")
    parser.add_argument("--seed", type=int, default=0, help="collection base seed (default: 0)")
    parser.add_argument("--episodes", type=int, default=None, help="evaluation episodes per task (default: config)")
    add_common_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import sys

    from cugro_ros.core.cugro.benchmark import run_benchmark
    from cugro_ros.core.cugro.checkpoint import CheckpointError
    from cugro_ros.core.cugro.config import ConfigError
    from cugro_ros.core.cugro.learner import LearnerError
    from cugro_ros.core.cugro.loops import ProgressLog
    from cugro_ros.core.cugro.methods import parse_methods
    from cugro_ros.core.data import DatasetError
    from cugro_ros.core.evaluation.report import format_table
    from cugro_ros.core.tasks import TaskSpecError

    try:
        if args.episodes is not None:
            args.overrides.append(f"evaluation.episodes={args.episodes}")
        config = load_config_from_args(args)
        methods = parse_methods(args.methods)
    except (ConfigError, ValueError) as exc:
        print(f"cugro benchmark-continual: {exc}", file=sys.stderr)
        return 2
    try:
        doc = run_benchmark(args.family, args.tasks, config, methods, args.out, args.datasets, args.collect_profile,
                            args.collect_jobs, args.seed, ProgressLog(enabled=not args.quiet))
    except (CheckpointError, LearnerError, DatasetError, TaskSpecError) as exc:
        print(f"cugro benchmark-continual: {exc}", file=sys.stderr)
        return 2
    print(format_table(doc))
    print(f"results: {args.out}/results.json")
    return 0
