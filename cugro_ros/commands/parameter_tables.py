"""`cugro parameter-tables`: the nodes' parameter tables of docs/interfaces.md, generated from their specs."""

from __future__ import annotations

import argparse

from cugro_ros.commands.arguments import rewrite_generated

NAME = "parameter-tables"
HELP = ("print every node's parameter table (from its parameter spec); --docs rewrites the generated tables of "
        "a Markdown page")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--docs", default=None, metavar="FILE",
                        help="replace the generated parameter tables of this Markdown file (docs/interfaces.md)")
    parser.add_argument("--check", action="store_true",
                        help="with --docs: change nothing, exit 1 if a table differs from its node's spec")


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from cugro_ros.core.parameter_spec import markdown_table
    from cugro_ros.runs.node_parameters import NODE_PARAMETERS, parameter_tables

    if args.docs is None:
        if args.check:
            print("cugro parameter-tables: --check needs --docs FILE", file=sys.stderr)
            return 2
        print("\n\n".join(f"{name}:\n\n{markdown_table(spec)}" for name, spec in NODE_PARAMETERS.items()))
        return 0
    code = rewrite_generated(Path(args.docs), parameter_tables, args.check,
                             f"cugro parameter-tables --docs {args.docs}", "parameter tables are not the nodes' specs")
    if code == 0 and not args.check:
        print(f"{args.docs}: {len(NODE_PARAMETERS)} parameter tables from the nodes' specs")
    return code
