"""`cugro agent-benchmark`: online agents (GAC with IQN / AIQN actors, TD3, SAC) on one gymnasium env
at equal environment steps over seeds: learning curves (JSON + PNG), resumable."""

from __future__ import annotations

import argparse

from cugro_ros.commands.arguments import output_dir, parse_seeds

NAME = "agent-benchmark"
HELP = "GAC (IQN / AIQN actor), TD3 and SAC on one gymnasium env over seeds: learning curves (JSON + PNG)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="LunarLanderContinuous-v3",
                        help="a gymnasium env id with a Box action space, or FAMILY:INDEX for a reference task of "
                        "the suite, e.g. halfcheetah_vel:4 (default LunarLanderContinuous-v3)")
    parser.add_argument("--agents", default="gac_iqn,gac_aiqn,td3,sac", help="comma-separated: gac_iqn, gac_aiqn, "
                        "td3, sac")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--steps", type=int, default=30_000, help="environment steps per run (default 30000)")
    parser.add_argument("--warmup", type=int, default=5_000, help="uniform-random steps before updates")
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--profile", default="cpu", help="collection profile whose sac / td3 / gac sections give "
                        "the hyperparameters (default cpu)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KIND.KEY=VALUE",
                        help="a hyperparameter on top of the profile's, e.g. --set gac.exploration=ou (repeatable; "
                        "KIND one of gac, td3, sac)")
    parser.add_argument("--out", type=output_dir, required=True, help="output directory (re-running resumes)")


def run(args: argparse.Namespace) -> int:
    import sys

    from cugro_ros.core.profiles import ConfigError, parse_overrides
    from cugro_ros.runs.agent_benchmark import markdown_table, run_benchmark

    try:
        overrides = parse_overrides(args.overrides, "--set")
        doc = run_benchmark(args.env, [a.strip() for a in args.agents.split(",") if a.strip()],
                            parse_seeds(args.seeds), args.steps, args.out,
                            profile=args.profile, warmup=args.warmup, eval_every=args.eval_every,
                            eval_episodes=args.eval_episodes, overrides=overrides,
                            log=lambda text: print(text, flush=True))
    except (ValueError, ConfigError) as exc:
        print(f"cugro agent-benchmark: {exc}", file=sys.stderr)
        return 2
    print(markdown_table(doc))
    print(f"wrote {args.out}/benchmark.json and {args.out}/curves.png")
    return 0
