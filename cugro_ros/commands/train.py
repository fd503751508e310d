"""`cugro train`: learn a task sequence with CuGRO (or a baseline), one checkpoint per task, resumable."""

from __future__ import annotations

import argparse

NAME = "train"
HELP = "train CuGRO or a baseline on datasets, one per task in order; checkpoint after each task"


def add_common_config_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="cpu", help="learner profile (test, cpu, paper) or a YAML file "
                        "(default: cpu)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value, e.g. --set critic.steps=2000 (repeatable)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars or phase lines")


def load_config_from_args(args: argparse.Namespace):
    from cugro_ros.core.cugro.config import load_config, parse_override

    overrides = dict(parse_override(o) for o in args.overrides)
    return load_config(args.config, overrides)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("datasets", nargs="+", metavar="DATASET",
                        help="one dataset per task, in order: an .mcap file, a directory of .mcap files, or .npz")
    parser.add_argument("--method", default="cugro",
                        help="cugro, no_distill, noise, oracle, finetune or multitask (default: cugro)")
    parser.add_argument("--out", required=True, help="run directory: task_NN/ checkpoints; an existing one resumes")
    parser.add_argument("--final", action="store_true",
                        help="the last DATASET ends the sequence (with state.train_on_final_task: false the "
                        "state model is not trained on it)")
    parser.add_argument("--evaluate", action="store_true",
                        help="after each task evaluate every learned task and write OUT/results.json")
    add_common_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import sys

    from cugro_ros.core.cugro.checkpoint import CheckpointError
    from cugro_ros.core.cugro.config import ConfigError
    from cugro_ros.core.cugro.datasets import load_sequence
    from cugro_ros.core.cugro.learner import LearnerError
    from cugro_ros.core.cugro.loops import ProgressLog
    from cugro_ros.core.cugro.methods import get_method
    from cugro_ros.core.cugro.trainer import ContinualTrainer
    from cugro_ros.core.data import DatasetError

    try:
        config = load_config_from_args(args)
        method = get_method(args.method)
        datasets = load_sequence(args.datasets)
    except (ConfigError, DatasetError, ValueError) as exc:
        print(f"cugro train: {exc}", file=sys.stderr)
        return 2
    log = ProgressLog(enabled=not args.quiet)
    log.info(f"cugro train: method {method.name}, config {config.profile or args.config}, {len(datasets)} task(s): "
             + ", ".join(f"{d.spec.describe()} ({len(d)} transitions)" for d in datasets))
    trainer = ContinualTrainer(config, method, args.out, log, final=args.final)
    on_task = None
    if args.evaluate:
        from cugro_ros.core.evaluation.continual import MethodEvaluator

        evaluator = MethodEvaluator(method.name, args.out, len(datasets), config, log, datasets)
        on_task = evaluator.on_task
    try:
        paths = trainer.run(datasets, on_task=on_task)
    except (CheckpointError, LearnerError) as exc:
        print(f"cugro train: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    if args.evaluate:
        from cugro_ros.core.evaluation.report import format_table, results_document

        entry = evaluator.finish(paths)
        doc = results_document({method.name: entry}, [d.spec.to_dict() for d in datasets], [], config.to_dict(),
                               config.evaluation.episodes, config.evaluation.seed)
        print(format_table(doc))
    return 0
