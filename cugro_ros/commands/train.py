"""`cugro train`: learn a task sequence with CuGRO (or a baseline), one checkpoint per task, resumable.

Runs unchanged under torchrun (data-parallel, docs/scale-out.md): every rank trains on its share of
each batch; rank 0 alone writes checkpoints, logs, results and prints.
"""

from __future__ import annotations

import argparse

from cugro_ros.commands.arguments import output_dir

NAME = "train"
HELP = "train CuGRO or a baseline on datasets, one per task in order; checkpoint after each task"


def add_common_config_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="cpu", help="learner profile (test, cpu, paper) or a YAML file "
                        "(default: cpu)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value, e.g. --set critic.steps=2000 (repeatable)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars or phase lines")
    parser.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard event files (by default "
                        "every phase's loss and every evaluation row go to OUT/tensorboard/, and OUT/losses.png)")


def load_config_from_args(args: argparse.Namespace):
    from cugro_ros.core.cugro.config import load_config
    from cugro_ros.core.profiles import parse_overrides

    return load_config(args.config, parse_overrides(args.overrides, "--set"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("datasets", nargs="+", metavar="DATASET",
                        help="one dataset per task, in order: an .mcap file, a directory of .mcap files, or .npz")
    parser.add_argument("--method", default="cugro",
                        help="cugro, cugro_paper, no_distill, noise, oracle, finetune or multitask (default: cugro)")
    parser.add_argument("--out", type=output_dir, required=True,
                        help="run directory: task_NN/ checkpoints; an existing one resumes")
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
    from cugro_ros.core.cugro.distributed import DistributedError, init_distributed, report_failure
    from cugro_ros.core.cugro.distributed import shutdown_distributed as shutdown
    from cugro_ros.core.cugro.learner import LearnerError
    from cugro_ros.core.cugro.methods import get_method
    from cugro_ros.core.data import DatasetError
    from cugro_ros.core.metrics import MetricsError

    where = "cugro train"

    def fail(exc: BaseException) -> int:
        report_failure(exc)      # under torchrun: into the failure summary too
        print(f"{where}: {exc}", file=sys.stderr, flush=True)
        return 2

    try:
        config = load_config_from_args(args)
        method = get_method(args.method)
        ctx = init_distributed(config)
        datasets = load_sequence(args.datasets)
    except (ConfigError, DatasetError, DistributedError, ValueError) as exc:
        return fail(exc)
    if ctx.active:
        where = f"cugro train ({ctx.label})"
    try:
        return _train(args, config, method, datasets, ctx)
    except (CheckpointError, LearnerError, DistributedError, MetricsError) as exc:
        return fail(exc)
    except Exception as exc:     # a crash: its traceback goes to torchrun's failure summary as well
        report_failure(exc)
        if ctx.active:
            print(f"{where}: failed ({type(exc).__name__}). A failure on one rank ends the whole job: the first "
                  f"one is torchrun's 'Root Cause'. A collective that timed out or lost its peer means another rank "
                  f"crashed, hung or was unreachable for distributed.timeout_s={config.distributed.timeout_s:g} s.",
                  file=sys.stderr, flush=True)
        raise
    finally:
        shutdown()


def _train(args: argparse.Namespace, config, method, datasets, ctx) -> int:
    from cugro_ros.core.progress import ProgressLog
    from cugro_ros.runs.trainer import ContinualTrainer

    log = ProgressLog(enabled=not args.quiet)
    log.info(f"cugro train: method {method.name}, config {config.profile or args.config}, {len(datasets)} task(s): "
             + ", ".join(f"{d.spec.describe()} ({len(d)} transitions)" for d in datasets)
             + (f"; data-parallel over {ctx.world_size} ranks ({ctx.backend})" if ctx.active else ""))
    trainer = ContinualTrainer(config, method, args.out, log, final=args.final, tensorboard=not args.no_tensorboard)
    on_task = None
    evaluate = args.evaluate and ctx.is_main    # evaluation and results: rank 0 only
    if evaluate:
        from cugro_ros.runs.method_evaluation import MethodEvaluator

        evaluator = MethodEvaluator(method.name, args.out, len(datasets), config, log, datasets)
        on_task = evaluator.on_task
    paths = trainer.run(datasets, on_task=on_task)
    if not ctx.is_main:
        return 0
    for p in paths:
        print(p)
    if evaluate:
        from cugro_ros.core.evaluation.report import format_table, results_document

        entry = evaluator.finish(paths)
        doc = results_document({method.name: entry}, [d.spec.to_dict() for d in datasets], [], config.to_dict(),
                               config.evaluation.episodes, config.evaluation.seed)
        print(format_table(doc))
    return 0
