"""`cugro evaluate`: episodes of a checkpoint on every task it has learned, with normalised scores."""

from __future__ import annotations

import argparse

from cugro_ros.commands.arguments import at_least

NAME = "evaluate"
HELP = "run fixed-seed episodes of a checkpoint on every task it knows; print returns and normalised scores"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="a task_NN/ checkpoint, or a run directory (its last checkpoint)")
    parser.add_argument("--episodes", type=at_least(1), default=None,
                        help="episodes per task (default: the config's, 10)")
    parser.add_argument("--seed", type=at_least(0), default=None,
                        help="episode e is reset with seed + e (default: config)")
    parser.add_argument("--deterministic", action="store_true", help="arg-max over candidates instead of sampling")
    parser.add_argument("--steps", type=int, default=None, help="acting sampler steps (default: the config's)")
    parser.add_argument("--solver", default=None, help="acting solver, e.g. dpmpp_2m or dpm_solver_3")
    parser.add_argument("--candidates", type=int, default=None, help="candidate actions per decision")
    parser.add_argument("--num-selected", type=int, default=None,
                        help="candidates drawn from softmax(alpha Q) and averaged (at most --candidates)")
    parser.add_argument("--alpha", type=float, default=None,
                        help="temperature of softmax(alpha Q); 0 draws the candidates uniformly (no critic)")
    parser.add_argument("--candidate-source", choices=("diffusion", "iqn"), default=None,
                        help="where the candidates come from: diffusion (the ODE) or iqn (the one-pass model of a "
                        "checkpoint trained with one_pass.enabled); default: the checkpoint's")
    parser.add_argument("--shared-candidates", type=int, default=None,
                        help="how many of the candidates come from the shared mu(a | s) of a checkpoint trained with "
                        "behavior.condition_dropout (ours; default: the config's, 0)")
    parser.add_argument("--json", default=None, help="also write the result as JSON to this file")


def run(args: argparse.Namespace) -> int:
    import sys

    from cugro_ros.core.cugro.checkpoint import CheckpointError
    from cugro_ros.core.cugro.config import ConfigError
    from cugro_ros.core.cugro.evaluation import evaluate_checkpoint
    from cugro_ros.core.evaluation.report import write_json
    from cugro_ros.runs.run_dir import latest_checkpoint

    try:
        path = latest_checkpoint(args.checkpoint)
        result = evaluate_checkpoint(path, args.episodes, args.seed, True if args.deterministic else None,
                                     steps=args.steps, solver=args.solver, num_candidates=args.candidates,
                                     num_selected=args.num_selected, alpha=args.alpha,
                                     candidates=args.candidate_source, shared_candidates=args.shared_candidates)
    except (CheckpointError, ConfigError, ValueError) as exc:
        print(f"cugro evaluate: {exc}", file=sys.stderr)
        return 2
    print(f"checkpoint {path} (method {result['method']}), {result['episodes']} episodes per task, seed "
          f"{result['seed']}, acting {result['acting']['solver']} x {result['acting']['steps']} steps")
    print(f"{'task':>4s}  {'spec':34s} {'return':>9s} {'score':>7s} {'seconds':>8s}")
    for k, spec, ret, score, sec in zip(result["tasks"], result["specs"], result["returns"], result["scores"],
                                        result["seconds"], strict=True):
        shown = f"{score:7.3f}" if score is not None else f"{'-':>7s}"
        desc = f"{spec['family']} {spec['params']}"
        print(f"{k:4d}  {desc[:34]:34s} {ret:9.2f} {shown} {sec:8.1f}")
    if args.json:
        write_json(args.json, result)
    return 0
