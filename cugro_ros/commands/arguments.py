"""argparse types shared by the subcommands: a bad value is a usage error (exit 2) before any work starts."""

from __future__ import annotations

import argparse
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
