"""`cugro benchmark-continual`: every method on the same task sequence; results JSON, plots, table."""

from __future__ import annotations

import argparse

from cugro_ros.commands.arguments import at_least, output_dir, parse_seeds
from cugro_ros.commands.train import add_common_config_arguments, load_config_from_args

NAME = "benchmark-continual"
HELP = ("collect (or reuse) datasets of a task family and run every method on the same sequence: "
        "results.json, score plots and a table")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--family", default="halfcheetah_vel", help="task family (default: halfcheetah_vel)")
    parser.add_argument("--tasks", type=int, default=4, help="number of tasks (the family's reference list)")
    parser.add_argument("--methods", default="cugro,oracle,finetune,noise,multitask",
                        help="comma-separated: cugro, cugro_paper, no_distill, noise, oracle, finetune, multitask")
    parser.add_argument("--out", type=output_dir, required=True, help="benchmark directory (re-running resumes)")
    parser.add_argument("--datasets", default=None, help="reuse the datasets in this directory instead of collecting")
    parser.add_argument("--collect-profile", default="cpu", help="collection profile when collecting (default: cpu)")
    parser.add_argument("--collect-jobs", type=int, default=1, help="parallel collection processes (default: 1)")
    parser.add_argument("--seed", type=at_least(0), default=0, help="collection base seed of a single run (default: 0)")
    parser.add_argument("--seeds", default=None, metavar="S,S,...",
                        help="learner seeds: one run per seed under OUT/collect_C/seed_S/, then OUT/aggregate.json "
                             "(mean, std, 95%% interval) with error-bar plots")
    parser.add_argument("--collect-seeds", default="0", metavar="C,C,...",
                        help="with --seeds: collection base seeds, one dataset set each (default: 0)")
    parser.add_argument("--aggregate-only", action="store_true",
                        help="with --seeds: aggregate the runs already finished under OUT, train nothing")
    parser.add_argument("--summary", default=None, metavar="FILE",
                        help="with --seeds: merge this family's per-run metrics into FILE "
                             "(docs/results/summary.json; `cugro results-summary` makes the README table)")
    parser.add_argument("--summary-name", default=None, metavar="NAME",
                        help="the entry's name in the summary (default: the family), e.g. for a sampled sequence "
                             "of a family beside its reference one")
    parser.add_argument("--episodes", type=at_least(1), default=None,
                        help="evaluation episodes per task (default: config)")
    parser.add_argument("--eval-seed", type=at_least(0), default=None,
                        help="first evaluation episode seed (episode e uses seed + e; default: config)")
    add_common_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import sys

    from cugro_ros.core.cugro.checkpoint import CheckpointError
    from cugro_ros.core.cugro.config import ConfigError
    from cugro_ros.core.cugro.learner import LearnerError
    from cugro_ros.core.cugro.methods import parse_methods
    from cugro_ros.core.data import DatasetError
    from cugro_ros.core.evaluation.aggregate import format_aggregate_table, update_summary
    from cugro_ros.core.evaluation.report import format_table
    from cugro_ros.core.metrics import MetricsError
    from cugro_ros.core.progress import ProgressLog
    from cugro_ros.core.tasks import TaskSpecError
    from cugro_ros.runs.benchmark import run_benchmark, run_seeds

    try:
        if args.episodes is not None:
            args.overrides.append(f"evaluation.episodes={args.episodes}")
        if args.eval_seed is not None:
            args.overrides.append(f"evaluation.seed={args.eval_seed}")
        config = load_config_from_args(args)
        methods = parse_methods(args.methods)
        seeds = parse_seeds(args.seeds, "--seeds") if args.seeds is not None else None
        collect_seeds = parse_seeds(args.collect_seeds, "--collect-seeds")
        if seeds is None and (args.aggregate_only or args.summary):
            raise ValueError("--aggregate-only and --summary need --seeds")
    except (ConfigError, ValueError) as exc:
        print(f"cugro benchmark-continual: {exc}", file=sys.stderr)
        return 2
    log = ProgressLog(enabled=not args.quiet)
    try:
        if seeds is None:
            doc = run_benchmark(args.family, args.tasks, config, methods, args.out, args.datasets,
                                args.collect_profile, args.collect_jobs, args.seed, log, not args.no_tensorboard)
            print(format_table(doc))
            print(f"results: {args.out}/results.json")
            return 0
        doc = run_seeds(args.family, args.tasks, config, methods, args.out, seeds, collect_seeds, args.datasets,
                        args.collect_profile, args.collect_jobs, log, train=not args.aggregate_only,
                        tensorboard=not args.no_tensorboard)
    except (CheckpointError, LearnerError, DatasetError, TaskSpecError, ValueError, MetricsError) as exc:
        print(f"cugro benchmark-continual: {exc}", file=sys.stderr)
        return 2
    print(format_aggregate_table(doc))
    print(f"aggregate: {args.out}/aggregate.json")
    if args.summary:
        path = update_summary(args.summary, args.summary_name or args.family, doc)
        print(f"summary: {path}")
    return 0
