"""`cugro pipeline`: the continual pipeline end to end, every node a separate process, over ROS topics."""

from __future__ import annotations

import argparse

NAME = "pipeline"
HELP = ("run the continual pipeline: simulator, collector, recorder, learner and policy nodes as processes; "
        "collect, record, learn at each switch, hot-reload, evaluate closed loop over topics")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="config/pipeline_default.yaml",
                        help="pipeline profile: a ROS parameter file with sections pipeline, simulator, collector, "
                        "recorder, learner, eval/simulator, eval/policy (default: config/pipeline_default.yaml; "
                        "also: pipeline_quick.yaml, pipeline_test.yaml, or a profile name: default, quick, test)")
    parser.add_argument("--out", default=None,
                        help="run directory (datasets/, checkpoints/, logs/, results.json, PNGs); default: the "
                        "profile's pipeline.out_dir/<timestamp>. An existing run directory is refused.")


def _profile_path(text: str):
    from pathlib import Path

    from cugro_ros.core.cugro.config import config_dirs

    path = Path(text)
    if path.suffix in (".yaml", ".yml") or "/" in text:
        return path
    for directory in config_dirs():
        candidate = directory / f"pipeline_{text}.yaml"
        if candidate.is_file():
            return candidate
    return path


def run(args: argparse.Namespace) -> int:
    import signal
    import sys
    import time
    from pathlib import Path

    from cugro_ros.ros_env import isolate_ros_env

    env = isolate_ros_env()   # before rclpy: loopback discovery, a ROS domain of our own (children inherit it)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from cugro_ros.core.pipeline import ProfileError, load_profile
    from cugro_ros.nodes.pipeline import Interrupted, PipelineError, PipelineRun
    from cugro_ros.nodes.simulator import ConfigError as SimulatorConfigError
    from cugro_ros.nodes.simulator import SimulatorConfig, build_sequence

    try:
        profile = load_profile(_profile_path(args.config))
        sim = {k: v for k, v in profile.params("simulator").items() if k in SimulatorConfig.__dataclass_fields__}
        tasks = build_sequence(SimulatorConfig(**sim))
    except (ProfileError, SimulatorConfigError, TypeError) as exc:
        print(f"cugro pipeline: {exc}", file=sys.stderr)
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
          f"  run directory {run_dir} (ROS_DOMAIN_ID {env['ROS_DOMAIN_ID']}, discovery on loopback)", flush=True)

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = PipelineRun(profile, run_dir, num_tasks, method, print_fn=lambda text: print(text, flush=True))

    def on_signal(signum, frame) -> None:
        if node.stop_requested:   # a second Ctrl-C: stop waiting for the nodes
            raise KeyboardInterrupt
        node.stop_requested = True
        print("\ncugro pipeline: stopping (finished datasets and checkpoints are kept) ...", flush=True)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    code = 0
    try:
        node.run()
        print(f"[{node.clock()}] all {num_tasks} tasks learned and evaluated over topics", flush=True)
    except Interrupted:
        code = 130
    except PipelineError as exc:
        print(f"cugro pipeline: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        try:
            written = node.write_results()
            node.stop_nodes()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            node.destroy_node()
            rclpy.try_shutdown()
    kept = {"datasets": sorted(str(p) for p in (run_dir / "datasets").glob("*.mcap")),
            "checkpoints": sorted(str(p) for p in (run_dir / "checkpoints").glob("task_[0-9][0-9]"))}
    print(f"cugro pipeline: {len(kept['datasets'])} dataset file(s) in {run_dir / 'datasets'}, "
          f"{len(kept['checkpoints'])} checkpoint(s) in {run_dir / 'checkpoints'}")
    for path in written:
        print(f"  wrote {path}")
    print(f"  node logs in {run_dir / 'logs'}; wall time {node.clock()}")
    return code
