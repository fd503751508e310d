"""The README and the docs hold together: every relative link resolves (file, and heading for `#anchor`
links, GitHub's way), every docs/results/... path quoted in README.md, docs/ or config/ exists, each docs
page says which kind it is (a guide, reference, an experiment record), and the README stays a front door.

No network, no ROS: plain text checks, a second or so.
"""

from __future__ import annotations

import glob
import re
import unicodedata
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
QUOTING = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md"), *(ROOT / "config").glob("*.yaml")])
KINDS = ("*A guide.", "*Reference.", "*An experiment record.")
# Pages that say their kind in a change of their own (their owner is rewriting them); drop a page from here
# once its first lines name its kind.
KIND_PENDING: set[str] = set()
README_MAX_LINES, README_MAX_WIDTH = 150, 200
GENERATED = ("<!-- results-summary:begin", "<!-- results-summary:end -->")   # `cugro results-summary --readme`

FENCE = re.compile(r"^\s*(```|~~~)")
CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+\1")
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
RESULTS_PATH = re.compile(r"docs/results/[A-Za-z0-9_./{}*,-]*")


def rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def prose_lines(path: Path, blank_code_spans: bool = True) -> list[tuple[int, str]]:
    """(line number, text) outside fenced code blocks, inline code spans blanked (a link in one is not a link)."""
    out, fenced = [], False
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append((number, CODE_SPAN.sub(lambda m: " " * len(m.group(0)), line) if blank_code_spans else line))
    return out


def slug(text: str) -> str:
    """GitHub's heading anchor (github-slugger): inline markup to its text, lower case, every character that
    is not a letter, digit, mark, `-`, `_` or space dropped, spaces to `-`."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", text)     # a link: its text
    text = re.sub(r"<[^>]+>", "", text).replace("`", "").replace("*", "")
    kept = (ch for ch in text.lower()
            if ch in "-_ " or unicodedata.category(ch)[0] in "LNM")
    return "".join(kept).replace(" ", "-")


@cache
def anchors(path: Path) -> frozenset[str]:
    seen: dict[str, int] = {}
    found = set()
    for _, line in prose_lines(path, blank_code_spans=False):
        m = HEADING.match(line)
        if not m:
            continue
        base = slug(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        found.add(base if n == 0 else f"{base}-{n}")
    return frozenset(found)


def links(path: Path):
    for number, line in prose_lines(path):
        for m in LINK.finditer(line):
            yield number, m.group(1)


def broken_links(path: Path) -> list[str]:
    problems = []
    for number, target in links(path):
        if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith("//"):
            continue    # http(s), mailto: not checked here (no network)
        file_part, _, anchor = target.partition("#")
        where = f"{rel(path)}:{number}: ({target})"
        if target.startswith("/"):
            problems.append(f"{where} is absolute: GitHub resolves it from the site root; use a relative path")
            continue
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            problems.append(f"{where}: no such file or directory")
            continue
        if anchor:
            if dest.is_dir() or dest.suffix != ".md":
                problems.append(f"{where}: an anchor into something that is not a Markdown page")
            elif anchor.lower() not in anchors(dest):
                problems.append(f"{where}: no heading with anchor #{anchor} in {rel(dest)}")
    return problems


def test_the_slugs_are_githubs():
    assert slug("Over ROS 2: the `collector` node") == "over-ros-2-the-collector-node"
    assert slug("The paper's mu(a | s) at this budget: what each change does") == \
        "the-papers-mua--s-at-this-budget-what-each-change-does"
    assert slug("One-pass candidates (ours, from seed 001)") == "one-pass-candidates-ours-from-seed-001"
    assert slug("After `kill -9`: `cugro dataset recover FILE`") == "after-kill--9-cugro-dataset-recover-file"


@pytest.mark.parametrize("page", PAGES, ids=rel)
def test_every_relative_link_resolves(page):
    problems = broken_links(page)
    assert not problems, "\n".join(problems)


def _exists(quoted: str) -> bool:
    """A quoted docs/results path: the file or directory, a glob, or a name with placeholders (seed_S,
    taskK, NAME) that some file matches."""
    path = quoted.rstrip(".,;:)").rstrip("/")
    if (ROOT / path).exists():
        return True
    patterns = [path] if any(c in path for c in "*?[") else []
    patterns.append(re.sub(r"[A-Z]+", "*", path))
    for brace in re.findall(r"\{([^}]*)\}", path):       # {json,md}: every alternative must exist
        return all(_exists(path.replace("{" + brace + "}", alt)) for alt in brace.split(","))
    return any(glob.glob(str(ROOT / p)) for p in patterns)


@pytest.mark.parametrize("page", QUOTING, ids=rel)
def test_every_quoted_results_path_exists(page):
    missing = []
    for number, line in enumerate(page.read_text().splitlines(), 1):
        for m in RESULTS_PATH.finditer(line):
            if not _exists(m.group(0)):
                missing.append(f"{rel(page)}:{number}: {m.group(0)}")
    assert not missing, "quoted docs/results paths that do not exist (renamed? compressed to .json.gz?):\n" + \
        "\n".join(missing)


@pytest.mark.parametrize("page", sorted([*(ROOT / "docs").glob("*.md"), *(ROOT / "docs" / "experiments").glob("*.md")]),
                         ids=rel)
def test_every_docs_page_says_which_kind_it_is(page):
    if rel(page) in KIND_PENDING:
        pytest.skip(f"{rel(page)}: its kind line comes with its owner's change")
    head = "\n".join(page.read_text().splitlines()[:6])
    assert any(kind in head for kind in KINDS), \
        f"{rel(page)}: its first lines say none of {', '.join(KINDS)}"
    if rel(page).startswith("docs/experiments/"):
        assert "*An experiment record." in head, f"{rel(page)}: docs/experiments/ holds experiment records only"


def test_the_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"
    inside, wide = False, []
    for number, line in enumerate(lines, 1):
        if line.startswith(GENERATED[0]):
            inside = True
        elif line.startswith(GENERATED[1]):
            inside = False
        elif not inside and len(line) > README_MAX_WIDTH:
            wide.append(f"README.md:{number}: {len(line)} characters")
    assert not wide, "lines over the width (the generated results block is the tool's):\n" + "\n".join(wide)
    text = "\n".join(lines)
    for needed in ("bash scripts/run.sh", "bash scripts/test.sh", "docs/your-robot.md", "docs/your-environment.md",
                   GENERATED[0], GENERATED[1]):
        assert needed in text, f"README.md no longer names {needed!r}"
