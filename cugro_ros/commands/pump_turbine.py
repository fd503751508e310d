"""`cugro pump-turbine calibrate | train | study`: the blow-out plant of seed 002: its calibration
against the thesis's Table 6, one of the thesis's agents trained on it, and the thesis's studies."""

from __future__ import annotations

import argparse

from cugro_ros.commands.arguments import at_least, output_dir, parse_seeds

NAME = "pump-turbine"
HELP = ("the pump-turbine blow-out plant (seed 002): calibrate the model against the thesis's Table 6, train "
        "the thesis's agents on it, run its studies")
STUDIES = ("algorithms", "network", "hyper", "validation", "extended", "matlab")
THESIS_AGENTS = ("dqn", "q_learning", "sarsa", "ac", "ppo", "trpo")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    cal = sub.add_parser("calibrate", help="find the best hysteresis and PID controllers and print the three "
                         "returns (last line: one JSON object)")
    cal.add_argument("--fit", action="store_true", help="search the model's free constants again from the defaults")
    cal.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                     help="a plant parameter, e.g. --set guide_vane=0.014 (repeatable)")
    tr = sub.add_parser("train", help="train one of the thesis's agents and print its training curve and the "
                        "episodes to the Table 6 thresholds (last line: one JSON object)")
    tr.add_argument("agent", choices=THESIS_AGENTS)
    tr.add_argument("--episodes", type=int, default=500)
    tr.add_argument("--seed", type=at_least(0), default=0)
    tr.add_argument("--hp", dest="hyperparameters", action="append", default=[], metavar="NAME=VALUE",
                    help="a hyperparameter of the agent's config, e.g. --hp lr=1e-3 (repeatable; JSON or YAML values)")
    tr.add_argument("--variant", choices=["discrete", "continuous", "extended"], default=None,
                    help="the set-up (default: discrete for dqn / q_learning / sarsa, continuous otherwise)")
    tr.add_argument("--sample-time", type=float, default=1.0)
    st = sub.add_parser("study", help="run one of the thesis's studies over seeds (resumable) and write "
                        "OUT/study.json and PNG plots")
    st.add_argument("name", choices=STUDIES)
    st.add_argument("--out", type=output_dir, required=True)
    st.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (default 0,1,2)")
    st.add_argument("--episodes", type=int, default=500, help="episodes per run (default 500)")
    st.add_argument("--continuous-episodes", type=int, default=None,
                    help="episodes per run of the continuous and extended set-ups (default: --episodes)")
    st.add_argument("--only", default="", help="comma-separated experiment names (e.g. D4.6,C4.6)")
    st.add_argument("--jobs", type=int, default=1, help="runs in parallel, one process and torch thread each")


def run(args: argparse.Namespace) -> int:
    if args.action == "train":
        return run_train(args)
    if args.action == "study":
        return run_study(args)
    return run_calibrate(args)


def run_train(args: argparse.Namespace) -> int:
    import json
    import sys

    import torch

    from cugro_ros.core.profiles import ConfigError, parse_overrides
    from cugro_ros.core.pump_turbine.training import train

    try:
        overrides = parse_overrides(args.hyperparameters, "--hp")
    except ConfigError as exc:
        print(f"cugro pump-turbine train: {exc}", file=sys.stderr)
        return 2
    if args.episodes < 1:
        print("cugro pump-turbine train: --episodes must be >= 1", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    every = max(1, args.episodes // 20)
    try:
        result = train(args.agent, args.episodes, seed=args.seed, overrides=overrides, variant=args.variant,
                       sample_time=args.sample_time,
                       progress=lambda e, avg: print(f"episode {e}: 15-episode average {avg:.2f}", flush=True)
                       if e % every == 0 else None)
    except ValueError as exc:
        print(f"cugro pump-turbine train: {exc}", file=sys.stderr)
        return 2
    doc = result.to_dict()
    print(f"best 15-episode average {result.best_average:.2f}; episodes to " +
          ", ".join(f"{k} %: {v if v is not None else 'not reached'}" for k, v in doc["episodes_to"].items()) +
          f" ({result.wall_s:.0f} s)")
    print(json.dumps({k: doc[k] for k in ("kind", "variant", "seed", "episodes_to", "best_average", "wall_s")}))
    return 0


def run_study(args: argparse.Namespace) -> int:
    import sys

    from cugro_ros.runs.pump_turbine_studies import run_study
    from cugro_ros.runs.pump_turbine_study_tables import difference_table, markdown_table, validation_table

    try:
        seeds = parse_seeds(args.seeds)
        only = [s.strip() for s in args.only.split(",") if s.strip()] or None
        if args.episodes < 1 or args.jobs < 1 or (args.continuous_episodes or 1) < 1:   # seeds: parse_seeds
            raise ValueError("--episodes, --continuous-episodes and --jobs must be >= 1")
        doc = run_study(args.name, args.out, seeds, args.episodes, only=only, jobs=args.jobs,
                        log=lambda text: print(text, flush=True), continuous_episodes=args.continuous_episodes)
    except ValueError as exc:
        print(f"cugro pump-turbine study: {exc}", file=sys.stderr)
        return 2
    print(markdown_table(doc))
    if args.name == "matlab":
        print("\nthe differences from MATLAB's PPO, one at a time:")
        print(difference_table(doc))
    table = validation_table(doc)
    if table:
        print("\nunseen set-ups (Tables 19-20):")
        print(table)
    print(f"wrote {args.out}/study.json and its plots")
    return 0


def run_calibrate(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    import sys

    from cugro_ros.core.profiles import ConfigError, build_dataclass, parse_overrides
    from cugro_ros.core.pump_turbine.calibration import FREE, TARGETS, TOLERANCE, calibrate, fit
    from cugro_ros.core.pump_turbine.plant import PlantError, PlantParams

    try:   # each NAME a field of PlantParams, its VALUE of the field's type
        params = build_dataclass(PlantParams, parse_overrides(args.overrides, "--set"), "--set")
    except (ConfigError, PlantError) as exc:
        print(f"cugro pump-turbine: {exc}", file=sys.stderr)
        return 2
    if args.fit:
        params = fit(params, log=lambda text: print(f"  fit {text}", flush=True))
    result = calibrate(params)
    print("plant constants: " + ", ".join(f"{n}={getattr(params, n):.6g}" for n in FREE) +
          f" (guide_vane={params.guide_vane} m, sample_time={params.sample_time} s)")
    print(f"best hysteresis: on at h >= {result['hysteresis'].on:.4f} m, off at h <= {result['hysteresis'].off:.4f} m")
    pid = result["pid"]
    print(f"best PID: setpoint {pid.setpoint:.4f} m, kp {pid.kp:.4g}, ki {pid.ki:.4g}, kd {pid.kd:.4g}")
    for key, target in TARGETS.items():
        value = result["returns"][key]
        print(f"{key:18s} {value:9.2f}  (thesis {target:7.2f}, {100 * result['relative_errors'][key]:.2f} % off)")
    ok = all(e <= TOLERANCE for e in result["relative_errors"].values())
    print(f"within {100 * TOLERANCE:.0f} %: {'yes' if ok else 'NO'}; plant {dataclasses.asdict(params)}")
    print(json.dumps({k: round(v, 4) for k, v in result["returns"].items()}))
    return 0
