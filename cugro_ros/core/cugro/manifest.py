"""A checkpoint's manifest.json, read and checked in one place (no torch: the nodes' path checks and
the pipeline coordinator read manifests without loading models). core/cugro/checkpoint.py has the rest.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

FORMAT = "cugro-checkpoint"
VERSION = 1
MANIFEST = "manifest.json"


class CheckpointError(ValueError):
    """A checkpoint is missing, from another format/version, incomplete or inconsistent."""


class ManifestEscape(CheckpointError):
    """The manifest names a file outside its checkpoint directory (or not a plain file name)."""


def manifest_file(path: str | os.PathLike, name: str, entry: Any) -> Path:
    """The file of the manifest's `files[name]` entry, inside the checkpoint directory `path`.

    A manifest is data from whoever wrote the directory, and the directory may have passed a path
    confinement check (runs/paths.py): so the file must be a plain file name (no directory part, no
    `..`, not absolute, no NUL, not empty) that still lies in `path` once symlinks are resolved.
    Raises CheckpointError naming the checkpoint, the entry and the rule; does not check existence.
    """
    path = Path(path)
    file = entry.get("file") if isinstance(entry, dict) else None
    where = f"checkpoint {path}: manifest entry files[{name!r}] = {file!r}"
    if not isinstance(file, str) or not file or "\x00" in file:
        raise ManifestEscape(f"{where} is not a non-empty file name without NUL characters")
    given = Path(file)
    if given.is_absolute():
        raise ManifestEscape(f"{where} is an absolute path: a manifest may only name files in its directory")
    if ".." in given.parts:
        raise ManifestEscape(f"{where} contains '..': a manifest may only name files in its directory")
    if len(given.parts) != 1:     # also "." (no parts): the directory itself
        raise ManifestEscape(f"{where} is not a plain file name: a manifest may only name files in its directory")
    joined = path / file
    # A symlinked weight file (or a dangling one) pointing outside would be opened by the loader.
    try:
        resolved, inside = joined.resolve(), path.resolve()
    except (OSError, RuntimeError) as exc:    # a symlink loop
        raise ManifestEscape(f"{where} cannot be resolved: {exc}") from None
    if not resolved.is_relative_to(inside):
        raise ManifestEscape(f"{where} resolves to '{resolved}' through a symlink that leaves the checkpoint "
                              "directory")
    return joined


def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
    path = Path(path)
    if not path.is_dir():
        raise CheckpointError(f"checkpoint {path} does not exist or is not a directory")
    manifest_path = path / MANIFEST
    if not manifest_path.is_file():
        raise CheckpointError(f"checkpoint {path}: missing file {manifest_path}")
    try:
        manifest = json.loads(manifest_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"checkpoint {manifest_path}: not valid JSON: {exc}") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {manifest_path}: format is {manifest.get('format')!r}, expected {FORMAT!r}"
                              if isinstance(manifest, dict) else f"checkpoint {manifest_path}: not a JSON object")
    if manifest.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {manifest_path}: format version {manifest.get('version')!r} is not "
                              f"supported (this build reads version {VERSION})")
    if not isinstance(manifest.get("files"), dict):
        raise CheckpointError(f"checkpoint {manifest_path}: field 'files' is missing")
    # Refuse a hostile manifest before anything is loaded, whichever files the caller then reads.
    for name, entry in manifest["files"].items():
        manifest_file(path, name, entry)       # ManifestEscape
    return manifest
