"""Which paths that arrive in messages a node may open: the confinement rule of the learner and policy nodes.

Anyone on the DDS domain can publish a dataset announcement, a learn request or a checkpoint
announcement, so a path taken from a message is accepted only if

1. it is a non-empty string without NUL characters and with no `..` component (even one that would
   resolve inside the root: a path that needs `..` is refused, not normalised);
2. it lies inside one of the configured roots once every symlink is resolved (the path and the roots
   are both resolved and compared, so a link inside a root that points outside is refused); a
   relative path is taken relative to the first root;
3. it is a finished dataset file (`finished_dataset`: an `.mcap` file whose writer finished it, with
   its summary and `cugro_dataset` record) or a complete checkpoint directory
   (`complete_checkpoint`: a `manifest.json` of kind `complete`, not a phase checkpoint
   `task_NN.partial/` or a hidden temp directory) whose manifest names only plain file names inside
   the directory (`manifest_escape` otherwise: an absolute path, a `..` component or a symlink that
   leaves it; the rule is `core.cugro.checkpoint.manifest_file`, which every loader applies too).

Every refusal is a `PathRefused` whose `reason` is one of REASONS (for counting) and whose message
names the path and the rule. ROS-free. Parameters (set by the operator) are not confined, messages are.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from cugro_ros.core.tasks import TaskSpec, TaskSpecError

REASONS = ("malformed", "dotdot", "no_root", "outside_root", "symlink_escape", "missing", "unfinished",
           "not_dataset", "not_checkpoint", "manifest_escape")


class PathRefused(ValueError):
    """A path from a message was refused; `reason` is one of REASONS."""

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


def confine(path: str, roots: Sequence[str | os.PathLike]) -> Path:
    """The resolved path if it passes rules 1 and 2 and exists; raises PathRefused."""
    if not isinstance(path, str) or not path or "\x00" in path:
        raise PathRefused(f"path {path!r} is not a plain non-empty string", "malformed")
    given = Path(path).expanduser()
    if ".." in given.parts:
        raise PathRefused(f"path '{path}' contains '..': refused", "dotdot")
    written = [Path(os.path.abspath(Path(r).expanduser())) for r in roots if str(r)]
    resolved_roots = [r.resolve() for r in written]
    if not resolved_roots:
        raise PathRefused(f"path '{path}' refused: no root directory is configured for paths in messages", "no_root")
    shown_roots = [str(r) for r in resolved_roots]
    lexical = Path(os.path.abspath(given if given.is_absolute() else written[0] / given))
    # Inside a root as written (a root may itself be reached through a symlink of its own).
    lexically_inside = any(lexical.is_relative_to(r) for r in (*written, *resolved_roots))
    if not os.path.lexists(lexical):
        if lexically_inside:
            shown = "" if given.is_absolute() else f" (relative: taken as '{lexical}', inside the first root)"
            raise PathRefused(f"path '{path}' does not exist{shown}", "missing")
        raise PathRefused(f"path '{path}' is outside the allowed roots {shown_roots}", "outside_root")
    resolved = lexical.resolve()
    if any(resolved.is_relative_to(r) for r in resolved_roots):
        return resolved
    if lexically_inside:
        raise PathRefused(f"path '{path}' resolves to '{resolved}' through a symlink that leaves the allowed "
                          f"roots {shown_roots}", "symlink_escape")
    raise PathRefused(f"path '{path}' is outside the allowed roots {shown_roots}", "outside_root")


def dataset_spec(path: Path) -> TaskSpec:
    """The task spec of a finished dataset file (from its summary, nothing decoded); raises PathRefused."""
    if path.suffix != ".mcap":
        raise PathRefused(f"'{path}' is not a dataset file (expected a .mcap file)", "not_dataset")
    from cugro_ros.core.data import DatasetError, dataset_info
    from cugro_ros.core.data.dataset_format import DATASET_METADATA, TASK_METADATA

    try:
        info = dataset_info(path)
    except DatasetError as exc:
        raise PathRefused(f"'{path}' is not a finished dataset file: {exc}", "unfinished") from None
    meta = info.get("metadata", {})
    if DATASET_METADATA not in meta:
        raise PathRefused(f"'{path}' has no '{DATASET_METADATA}' record: its writer did not finish it "
                          "(`cugro dataset recover` makes a finished copy)", "unfinished")
    spec = meta.get(TASK_METADATA, {}).get("task_spec")
    try:
        return TaskSpec.from_dict(spec) if isinstance(spec, dict) else TaskSpec.from_json(str(spec))
    except TaskSpecError as exc:
        raise PathRefused(f"'{path}': its task spec is invalid: {exc}", "not_dataset") from None


def finished_dataset(path: str, roots: Sequence[str | os.PathLike]) -> tuple[Path, TaskSpec]:
    """A path from a message that must be a finished dataset file inside `roots`: (resolved path, its spec)."""
    resolved = confine(path, roots)
    if not resolved.is_file():
        raise PathRefused(f"'{path}' is not a regular file", "not_dataset")
    return resolved, dataset_spec(resolved)


def complete_checkpoint(path: str, roots: Sequence[str | os.PathLike]) -> Path:
    """A path from a message that must be a complete checkpoint directory inside `roots`."""
    return check_complete_checkpoint(confine(path, roots), path)


def check_complete_checkpoint(resolved: Path, shown: str | None = None) -> Path:
    """`resolved` is a complete (not phase, not temp) checkpoint directory; raises PathRefused."""
    shown = shown or str(resolved)
    if not resolved.is_dir():
        raise PathRefused(f"checkpoint '{shown}' is not a directory", "not_checkpoint")
    if resolved.name.startswith(".") or resolved.name.endswith(".partial"):
        raise PathRefused(f"checkpoint '{shown}' is a temporary or phase checkpoint, not a complete one", "unfinished")
    # One reader of manifests (core/cugro/manifest.py, torch-free): format, version, and every file it
    # names confined to the directory (a manifest could name a file anywhere).
    from cugro_ros.core.cugro.manifest import CheckpointError, ManifestEscape, read_manifest

    try:
        data = read_manifest(resolved)
    except ManifestEscape as exc:
        raise PathRefused(f"checkpoint '{shown}' refused: {exc}", "manifest_escape") from None
    except CheckpointError as exc:
        raise PathRefused(f"checkpoint '{shown}': {exc}", "not_checkpoint") from None
    if data.get("kind") != "complete":
        raise PathRefused(f"checkpoint '{shown}' is of kind {data.get('kind')!r}, not a complete checkpoint",
                          "unfinished")
    return resolved
