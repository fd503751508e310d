"""Checkpoint directories: written atomically, loaded safely, checked before use.

A checkpoint is a directory:

    manifest.json       format name and version, method, config, task specs, normalisers, return
                        statistics, per-phase timing, and for each weight file its tensor shapes
    behavior.pt         plain state_dicts saved with torch.save, loaded with weights_only=True
    state.pt            (only for methods that replay generated states)
    critic.pt
    replay.npz          phase checkpoints only: the pseudo data of the task in progress
                        (numpy, loaded with allow_pickle=False)

`write_checkpoint` writes everything into a hidden temp directory next to the target and renames it
into place, so a crash leaves either the previous checkpoint or the new one, never half of one.
`read_checkpoint` refuses a wrong format/version, a missing file or a tensor whose shape differs
from the manifest, with a `CheckpointError` naming the path. Every file the manifest names must be a
plain file name inside the checkpoint directory (`manifest_file`): a manifest cannot make a loader
open a file elsewhere, by `..`, an absolute path or a symlink that leaves the directory.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cugro_ros.core.cugro.manifest import (
    FORMAT,
    MANIFEST,
    VERSION,
    CheckpointError,
    ManifestEscape,
    manifest_file,
    read_manifest,
)

__all__ = ["FORMAT", "MANIFEST", "VERSION", "CheckpointError", "ManifestEscape", "manifest_file", "read_manifest",
           "load_into", "read_arrays", "read_weights", "shapes_of", "write_checkpoint"]


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_file(path: Path, write) -> None:
    with open(path, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())


def shapes_of(state_dict: dict[str, torch.Tensor]) -> dict[str, list[int]]:
    return {k: list(v.shape) for k, v in state_dict.items()}


def write_checkpoint(path: str | os.PathLike, manifest: dict[str, Any], weights: dict[str, dict[str, torch.Tensor]],
                     arrays: dict[str, np.ndarray] | None = None) -> Path:
    """Atomically (re)place the checkpoint directory `path`.

    `weights` maps a model name to its state_dict (saved as `<name>.pt`); `arrays` (optional) go to
    replay.npz. The manifest gets `format`, `version` and the weight files' shapes added.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        files: dict[str, Any] = {}
        for name, state_dict in weights.items():
            sd = {k: v.detach().cpu().contiguous() for k, v in state_dict.items()}
            _write_file(tmp / f"{name}.pt", lambda f, sd=sd: torch.save(sd, f))
            files[name] = {"file": f"{name}.pt", "shapes": shapes_of(sd)}
        if arrays:
            _write_file(tmp / "replay.npz", lambda f: np.savez(f, **arrays))
            files["replay"] = {"file": "replay.npz", "shapes": {k: list(v.shape) for k, v in arrays.items()}}
        full = {"format": FORMAT, "version": VERSION, **manifest, "files": files}
        text = json.dumps(full, indent=1, sort_keys=True, allow_nan=True)
        _write_file(tmp / MANIFEST, lambda f: f.write(text.encode()))
        _fsync_dir(tmp)
        if path.exists():
            # rename(2) cannot replace a non-empty directory: move the old one aside first.
            old = path.parent / f".{path.name}.old-{uuid.uuid4().hex[:8]}"
            os.rename(path, old)
            os.rename(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def read_weights(path: str | os.PathLike, manifest: dict[str, Any], name: str) -> dict[str, torch.Tensor]:
    """The state_dict `name` (weights_only load), checked against the manifest's shapes."""
    path = Path(path)
    entry = manifest["files"].get(name)
    if entry is None:
        raise CheckpointError(f"checkpoint {path}: manifest lists no weights '{name}'")
    file = manifest_file(path, name, entry)
    if not file.is_file():
        raise CheckpointError(f"checkpoint {path}: missing file {file}")
    try:
        state_dict = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for corrupt/unsafe files
        raise CheckpointError(f"checkpoint {file}: cannot be loaded safely: {_load_refusal(exc)}") from None
    if not isinstance(state_dict, dict) or not all(isinstance(v, torch.Tensor) for v in state_dict.values()):
        raise CheckpointError(f"checkpoint {file}: is not a plain state_dict of tensors")
    expected = entry.get("shapes", {})
    if shapes_of(state_dict) != expected:
        raise CheckpointError(f"checkpoint {file}: tensor shapes do not match {path / MANIFEST}: "
                              f"{_shape_diff(expected, shapes_of(state_dict))}")
    return state_dict


# What torch.load(weights_only=True) refused, in one line. PyTorch's own message runs to a dozen lines and
# advises "Re-running torch.load with weights_only set to False will likely succeed": for a file that
# holds a pickled object that is the advice to run it, so it is never passed on.
_UNSUPPORTED_GLOBAL = re.compile(r"Unsupported global: GLOBAL ([\w.]+)")


def _load_refusal(exc: Exception) -> str:
    text = str(exc)
    found = _UNSUPPORTED_GLOBAL.search(text)
    if found:
        return (f"it holds a pickled Python object ({found.group(1)}), not only tensors; "
                "a checkpoint's weight files are plain state_dicts")
    if "Weights only load failed" in text:
        return "it holds pickled data other than tensors; a checkpoint's weight files are plain state_dicts"
    if "zip archive" in text or "central directory" in text or isinstance(exc, EOFError):
        return "not a complete PyTorch file (truncated or damaged)"
    first = next((line.strip() for line in text.splitlines() if line.strip()), type(exc).__name__)
    return first[:200]


def read_arrays(path: str | os.PathLike, manifest: dict[str, Any]) -> dict[str, np.ndarray] | None:
    path = Path(path)
    entry = manifest["files"].get("replay")
    if entry is None:
        return None
    file = manifest_file(path, "replay", entry)
    if not file.is_file():
        raise CheckpointError(f"checkpoint {path}: missing file {file}")
    try:
        with np.load(file, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as exc:
        raise CheckpointError(f"checkpoint {file}: cannot be read: {exc}") from exc
    got = {k: list(v.shape) for k, v in arrays.items()}
    if got != entry.get("shapes"):
        raise CheckpointError(f"checkpoint {file}: arrays do not match {path / MANIFEST}: "
                              f"{_shape_diff(entry.get('shapes', {}), got)}")
    return arrays


def load_into(module: torch.nn.Module, state_dict: dict[str, torch.Tensor], where: str) -> None:
    """load_state_dict with an error naming `where` and the first mismatching tensor."""
    own = shapes_of(module.state_dict())
    got = shapes_of(state_dict)
    if own != got:
        raise CheckpointError(f"checkpoint {where}: does not fit the model built from its manifest: "
                              f"{_shape_diff(own, got)}")
    module.load_state_dict(state_dict)


def _shape_diff(expected: dict[str, list[int]], got: dict[str, list[int]]) -> str:
    missing = sorted(set(expected) - set(got))
    extra = sorted(set(got) - set(expected))
    if missing:
        return f"missing tensor(s) {missing[:3]}"
    if extra:
        return f"unexpected tensor(s) {extra[:3]}"
    for key in expected:
        if list(expected[key]) != list(got[key]):
            return f"tensor '{key}' has shape {got[key]}, expected {expected[key]}"
    return "no difference"
