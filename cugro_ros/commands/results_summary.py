"""`cugro results-summary`: the README's results table, generated from docs/results/summary.json."""

from __future__ import annotations

import argparse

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

    path = Path(args.summary)
    try:
        summary = json.loads(path.read_text())
        table = format_summary_table(summary)
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        print(f"cugro results-summary: {path}: not a readable results summary ({type(exc).__name__}: {exc})",
              file=sys.stderr)
        return 2
    if args.readme is None:
        print(table)
        return 0
    readme = Path(args.readme)
    try:
        text = readme.read_text()
        new = replace_readme_table(text, table)
    except (OSError, ValueError) as exc:
        print(f"cugro results-summary: {readme}: {exc}", file=sys.stderr)
        return 2
    if args.check:
        if new != text:
            print(f"cugro results-summary: {readme}'s table is not the one {path} gives; run "
                  f"`cugro results-summary --readme {readme}`", file=sys.stderr)
            return 1
        return 0
    readme.write_text(new)
    print(f"{readme}: table from {path} ({len(summary['families'])} families)")
    return 0
