"""`cugro results-summary`: the README's results table, generated from docs/results/summary.json."""

from __future__ import annotations

import argparse

from cugro_ros.commands.arguments import rewrite_generated

NAME = "results-summary"
HELP = ("print the results table of a summary file (benchmark-continual --summary); --readme rewrites the "
        "README's generated block")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--summary", default="docs/results/summary.json", help="summary file (default: %(default)s)")
    parser.add_argument("--readme", default=None, metavar="FILE",
                        help="replace the generated block of this Markdown file with the table")
    parser.add_argument("--check", action="store_true",
                        help="with --readme: change nothing, exit 1 if the block differs from the summary")


def run(args: argparse.Namespace) -> int:
    import json
    import sys
    from pathlib import Path

    from cugro_ros.core.evaluation.aggregate import format_summary_table, replace_readme_table
    from cugro_ros.core.files import read_json

    path = Path(args.summary)
    try:
        summary = read_json(path)   # or path.gz
        table = format_summary_table(summary)
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        print(f"cugro results-summary: {path}: not a readable results summary ({type(exc).__name__}: {exc})",
              file=sys.stderr)
        return 2
    if args.readme is None:
        print(table)
        return 0
    code = rewrite_generated(Path(args.readme), lambda text: replace_readme_table(text, table), args.check,
                             f"cugro results-summary --readme {args.readme}", f"table is not the one {path} gives")
    if code == 0 and not args.check:
        print(f"{args.readme}: table from {path} ({len(summary['families'])} families)")
    return code
