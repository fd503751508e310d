"""`cugro tasks`: list task families or print task specs as JSON lines."""

from __future__ import annotations

import argparse
import sys

from cugro_ros.commands.arguments import at_least

NAME = "tasks"
HELP = "list task families, or print a family's reference/sampled task specs as JSON lines"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("family", nargs="?", help="task family (omit to list families)")
    parser.add_argument("-n", type=int, default=None, help="number of tasks")
    parser.add_argument("--sample-seed", type=at_least(0), default=None, help="sample tasks with this seed instead "
                        "of the reference list")
    parser.add_argument("--horizon", type=int, default=200)


def run(args: argparse.Namespace) -> int:
    from cugro_ros.core.tasks import FAMILIES, TaskSpecError, get_family

    if not args.family:
        for family in FAMILIES.values():
            print(f"{family.name:16s} {family.env_id:15s} {family.doc}")
        return 0
    try:
        family = get_family(args.family)
        if args.sample_seed is None:
            specs = family.reference_tasks(args.n, args.horizon)
        else:
            specs = family.sample(5 if args.n is None else args.n, args.sample_seed, args.horizon)
    except TaskSpecError as exc:
        print(f"cugro {NAME}: {exc}", file=sys.stderr)
        return 2
    for spec in specs:
        print(spec.to_json())
    return 0
