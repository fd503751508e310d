"""`cugro results-compare`: what one change does, a method in two multi-seed benchmarks paired run by run."""

from __future__ import annotations

import argparse

NAME = "results-compare"
HELP = "paired per-run differences of a method between two benchmark aggregates (base, variant)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("base", help="aggregate.json[.gz] (or its benchmark directory) of the reference setting")
    parser.add_argument("variant", help="aggregate.json[.gz] (or its benchmark directory) of the changed setting")
    parser.add_argument("--method", default="cugro", help="method compared (default: %(default)s)")
    parser.add_argument("--variant-method", default=None,
                        help="the variant's method when it differs (e.g. cugro against cugro_paper)")
    parser.add_argument("--against-references", action="store_true",
                        help="base holds the finetune and oracle: the variant's method's margin over finetune, "
                             "gap closed and ratio to oracle against them, paired by run (base need not have "
                             "the method; where it has, the paired comparison follows)")
    parser.add_argument("--json", default=None, metavar="FILE", help="also write the comparison as JSON")


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from cugro_ros.core.evaluation.compare import (
        against_references,
        compare,
        format_against_references,
        format_comparison,
    )
    from cugro_ros.core.evaluation.report import write_json
    from cugro_ros.core.files import read_json

    docs = []
    for given in (args.base, args.variant):
        path = Path(given)
        if path.is_dir():
            path = path / "aggregate.json"
        try:
            docs.append((path, read_json(path)))   # aggregate.json, or aggregate.json.gz beside it
        except (OSError, ValueError) as exc:
            print(f"cugro results-compare: {path}: not a readable aggregate ({exc})", file=sys.stderr)
            return 2
    (base_path, base), (variant_path, variant) = docs
    method = args.variant_method or args.method
    try:
        if args.against_references:
            doc = against_references(base, variant, method, str(base_path), str(variant_path))
            print(format_against_references(doc))
            if args.method in base.get("methods", {}):
                doc["comparison"] = compare(base, variant, args.method, args.variant_method, str(base_path),
                                            str(variant_path))
                print("\n" + format_comparison(doc["comparison"]))
        else:
            doc = compare(base, variant, args.method, args.variant_method, str(base_path), str(variant_path))
            print(format_comparison(doc))
    except (ValueError, KeyError, TypeError) as exc:
        print(f"cugro results-compare: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(f"comparison: {write_json(args.json, doc)}")
    return 0
