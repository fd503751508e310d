"""`cugro`: the command-line entry point (collect, dataset tools, train, evaluate, pipeline...)."""

from __future__ import annotations

import argparse
import importlib
import sys

from cugro_ros import __version__
from cugro_ros.commands import COMMAND_MODULES


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    parser = argparse.ArgumentParser(prog="cugro", description="Continual offline RL with CuGRO on ROS 2.")
    parser.add_argument("--version", action="version", version=f"cugro_ros {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = {}
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"cugro_ros.commands.{name}")
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        modules[module.NAME] = module
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 2
    try:
        return int(modules[args.command].run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
