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
    parser.add_argument("--shipped", default=None, metavar="PROFILE",
                        help="only the entries that ran this learner profile as shipped (no --set but the "
                             "seed and the evaluation episodes), e.g. cpu: the README's table")
    parser.add_argument("--check", action="store_true",
                        help="with --readme: change nothing, exit 1 if the block differs from the summary")


def run(args: argparse.Namespace) -> int:
    import json
    import sys
    from pathlib import Path

    from cugro_ros.core.evaluation.aggregate import as_shipped, format_summary_table, replace_readme_table
    from cugro_ros.core.files import read_json

    path = Path(args.summary)
    try:
        summary = read_json(path)   # or path.gz
        if args.shipped is not None:
            shipped = _profile(args.shipped)
            if shipped is None:
                return 2
            every = len(summary["families"])
            summary = {"families": {name: entry for name, entry in summary["families"].items()
                                    if as_shipped(entry, shipped)}}     # the config names its profile too
        if args.shipped is not None and not summary["families"]:
            table = f"No entry of the summary ({every}) has run profile `{args.shipped}` as shipped yet."
        else:
            table = format_summary_table(summary, args.shipped)
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        print(f"cugro results-summary: {path}: not a readable results summary ({type(exc).__name__}: {exc})",
              file=sys.stderr)
        return 2
    if args.readme is None:
        print(table)
        return 0
    shipped_flag = f"--shipped {args.shipped} " if args.shipped is not None else ""
    code = rewrite_generated(Path(args.readme), lambda text: replace_readme_table(text, table), args.check,
                             f"cugro results-summary {shipped_flag}--readme {args.readme}",
                             f"table is not the one {path} gives")
    if code == 0 and not args.check:
        which = f" of profile `{args.shipped}` as shipped" if args.shipped is not None else ""
        print(f"{args.readme}: table from {path} ({len(summary['families'])} entries{which})")
    return code


def _profile(name: str) -> dict | None:
    """Learner profile `name` as shipped, as a dict (None, and the reason on stderr, when there is none)."""
    import sys

    from cugro_ros.core.cugro.config import ConfigError, load_config

    try:
        return load_config(name).to_dict()
    except (ConfigError, OSError) as exc:
        print(f"cugro results-summary: --shipped {name}: {exc}", file=sys.stderr)
        return None
