"""A run directory: one complete checkpoint per learned task and at most one phase checkpoint.

    RUN/task_00/            complete checkpoint after learning task 0 (core/cugro/checkpoint.py)
    RUN/task_01/            ... after task 1
    RUN/task_02.partial/    phase checkpoint of the task in progress (replaced after every phase,
                            removed once task_02/ is written)

The trainer (`cugro train`, the benchmark), the learner node's worker and the learner node itself all
read run directories through these functions: which checkpoints are complete, the newest one, where
the partial one goes, what the directory was trained with and whether a new run may continue it.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from cugro_ros.core.cugro.manifest import MANIFEST, CheckpointError, read_manifest

_COMPLETE = re.compile(r"^task_(\d+)$")
# Settings that do not change what is learned; a resumed run may change them.
_RESUME_FREE = {"profile", "log_every", "torch_threads", "device", "evaluation", "acting",
                "distributed.backend", "distributed.timeout_s", "precision.acting"}


def checkpoint_name(position: int) -> str:
    return f"task_{position:02d}"


def completed_checkpoints(out_dir: str | Path) -> dict[int, Path]:
    """{position: path} of the complete checkpoints in a run directory."""
    out = {}
    root = Path(out_dir)
    if root.is_dir():
        for child in root.iterdir():
            match = _COMPLETE.match(child.name)
            if match and child.is_dir():
                out[int(match.group(1))] = child
    return dict(sorted(out.items()))


def latest_checkpoint(out_dir: str | Path) -> Path:
    """The newest complete checkpoint of a run directory (or `out_dir` itself if it is one)."""
    root = Path(out_dir)
    if (root / MANIFEST).is_file():
        return root
    done = completed_checkpoints(root)
    if not done:
        raise CheckpointError(f"{root} holds no complete checkpoint (task_NN/ directories)")
    return done[max(done)]


def config_differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ and change what is learned (`steps` is moot where both set `epochs`)."""
    keys = []
    for key in sorted(set(a) | set(b)):
        dotted = f"{prefix}{key}"
        if dotted in _RESUME_FREE:
            continue
        if key == "steps" and a.get("epochs") is not None and a.get("epochs") == b.get("epochs"):
            continue
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            keys += config_differences(va, vb, dotted + ".")
        elif va != vb:
            keys.append(dotted)
    return keys


def partial_checkpoint(run_dir: str | Path, position: int) -> Path:
    """Where the phase checkpoint of the task at `position` lives."""
    return Path(run_dir) / f"{checkpoint_name(position)}.partial"


def stored_run(run_dir: str | Path) -> tuple[str, dict[str, Any]] | None:
    """(method, config dict) the run directory's newest complete checkpoint was trained with; None if
    it has none. CheckpointError when that manifest is unreadable."""
    done = completed_checkpoints(run_dir)
    if not done:
        return None
    manifest = read_manifest(done[max(done)])
    try:
        return str(manifest["method"]), dict(manifest["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {done[max(done)]}: manifest has no method/config ({exc})") from None


def incompatibility(where: str | Path, stored_method: str, stored_config: dict[str, Any], method: str,
                    config: dict[str, Any]) -> str | None:
    """Why a run of `method` with `config` cannot continue what `where` holds; None when it can."""
    if stored_method != method:
        return f"{where} was trained with method '{stored_method}', this run uses '{method}'"
    diff = config_differences(stored_config, config)
    if diff:
        return f"{where} was trained with a different config (differs in {', '.join(diff[:6])})"
    return None
