"""`cugro tasks`: list task families or print task specs as JSON lines."""

from __future__ import annotations

import argparse
import sys

from cugro_ros.commands.arguments import at_least

NAME = "tasks"
HELP = "list task families (built in and from installed packages), or print a family's or a task file's specs"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("family", nargs="?", help="task family (omit to list families)")
    parser.add_argument("-n", type=int, default=None, help="number of tasks")
    parser.add_argument("--sample-seed", type=at_least(0), default=None, help="sample tasks with this seed instead "
                        "of the reference list")
    parser.add_argument("--horizon", type=int, default=200)
    parser.add_argument("--task-file", metavar="FILE", help="print the specs a task file describes instead "
                        "(checks it, families defined in it included)")


def _list() -> int:
    from cugro_ros.core.families.registry import entry_point_families
    from cugro_ros.core.tasks import known_families

    for family in known_families().values():
        env = family.env_id or ("(robot)" if family.robot else "(env_factory)")
        print(f"{family.name:16s} {env:26s} {family.doc}  [{family.source}]")
    for name, error in sorted(entry_point_families()[1].items()):
        print(f"{name:16s} {'(unusable)':26s} {error}")
    return 0


def run(args: argparse.Namespace) -> int:
    from cugro_ros.core.task_sequence import family_sequence, load_task_file
    from cugro_ros.core.tasks import TaskSpecError

    if args.task_file and (args.family or args.sample_seed is not None or args.n is not None):
        print(f"cugro {NAME}: --task-file takes no family, -n or --sample-seed", file=sys.stderr)
        return 2
    if not args.family and not args.task_file:
        return _list()
    try:
        if args.task_file:
            specs = load_task_file(args.task_file)
        else:
            n = 5 if args.n is None and args.sample_seed is not None else args.n
            specs = family_sequence(args.family, n, args.sample_seed, args.horizon)
    except TaskSpecError as exc:
        print(f"cugro {NAME}: {exc}", file=sys.stderr)
        return 2
    for spec in specs:
        print(spec.to_json())
    return 0
