"""argparse types shared by the subcommands: a bad value is a usage error (exit 2) before any work starts;
and `rewrite_generated`, the one way a command rewrites (or checks) the generated blocks of a docs page.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path


def output_dir(text: str) -> str:
    """A directory to write into: it may not exist yet, but neither it nor a parent may be a file (mkdir would
    fail with a traceback after the work began)."""
    path = Path(text).expanduser()
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                what = "is a file" if p == path else f"has a file in its path ({p})"
                raise argparse.ArgumentTypeError(f"'{text}' {what}, not a directory")
            break
    return text


def at_least(low: int):
    """An argparse type: an integer >= low."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{text} is not >= {low}")
        return value
    return parse


def parse_seeds(text: str, flag: str = "--seeds") -> list[int]:
    """A comma-separated list of distinct seeds >= 0; ValueError naming `flag` otherwise."""
    try:
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{flag} must be comma-separated integers, got '{text}'") from None
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValueError(f"{flag} must list distinct seeds >= 0, got '{text}'")
    return seeds


def rewrite_generated(page: Path, rewrite: Callable[[str], str], check: bool, command: str, stale: str) -> int:
    """Replace `page`'s generated blocks with `rewrite(text)` (ValueError: a block is missing), or with `check`
    change nothing and say whether they are current; the exit code: 0 written or current, 1 stale, 2 no page
    or no block. `command`: the `cugro ...` line that rewrites them; `stale`: what the page's blocks are then."""
    name = " ".join(command.split()[:2])
    try:
        text = page.read_text()
        new = rewrite(text)
    except (OSError, ValueError) as exc:
        print(f"{name}: {page}: {exc}", file=sys.stderr)
        return 2
    if check:
        if new != text:
            print(f"{name}: {page}'s {stale}; run `{command}`", file=sys.stderr)
            return 1
        return 0
    page.write_text(new)
    return 0
