"""A run directory: one complete checkpoint per learned task and at most one phase checkpoint.

    RUN/task_00/            complete checkpoint after learning task 0 (core/cugro/checkpoint.py)
    RUN/task_01/            ... after task 1
    RUN/task_02.partial/    phase checkpoint of the task in progress (replaced after every phase,
                            removed once task_02/ is written)
    RUN/learner_state.json  the learner node's ledger: tasks learned (from which files) and queued

The trainer (`cugro train`, the benchmark), the learner node's worker and the learner node itself all
read run directories through these functions: which checkpoints are complete, the newest one, where
the partial one goes, what the directory was trained with and whether a new run may continue it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from cugro_ros.core.cugro.manifest import MANIFEST, CheckpointError, read_manifest
from cugro_ros.core.cugro.methods import get_method
from cugro_ros.core.files import write_json_atomic

LEDGER = "learner_state.json"
LEDGER_FORMAT = "cugro-learner-state"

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


def config_differences(a: dict, b: dict, prefix: str = "", unused: tuple[str, ...] = ()) -> list[str]:
    """Dotted keys whose values differ and change what is learned (`steps` is moot where both set `epochs`;
    `unused` names sections the method never reads)."""
    keys = []
    for key in sorted(set(a) | set(b)):
        dotted = f"{prefix}{key}"
        if dotted in _RESUME_FREE or dotted in unused:
            continue
        if key == "steps" and a.get("epochs") is not None and a.get("epochs") == b.get("epochs"):
            continue
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            keys += config_differences(va, vb, dotted + ".", unused)
        elif va != vb:
            keys.append(dotted)
    return keys


def partial_checkpoint(run_dir: str | Path, position: int) -> Path:
    """Where the phase checkpoint of the task at `position` lives."""
    return Path(run_dir) / f"{checkpoint_name(position)}.partial"


def stored_run(run_dir: str | Path) -> tuple[str, dict[str, Any]] | None:
    """(method, config dict) the run directory's newest complete checkpoint was trained with, its config
    completed with this version's defaults; None if it has none. CheckpointError when that manifest is
    unreadable or its config is not one this version can read."""
    done = completed_checkpoints(run_dir)
    if not done:
        return None
    from cugro_ros.core.cugro.config import CuGROConfig

    manifest = read_manifest(done[max(done)])
    where = f"checkpoint {done[max(done)]}"
    try:
        method, stored = str(manifest["method"]), dict(manifest["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{where}: manifest has no method/config ({exc})") from None
    # As this version reads it: a section added since it was written has its default (what it was trained with)
    try:
        return method, CuGROConfig.from_record(stored, f"{where}/manifest.json config").to_dict()
    except ValueError as exc:
        raise CheckpointError(str(exc)) from None


def incompatibility(where: str | Path, stored_method: str, stored_config: dict[str, Any], method: str,
                    config: dict[str, Any]) -> str | None:
    """Why a run of `method` with `config` cannot continue what `where` holds; None when it can."""
    if stored_method != method:
        return f"{where} was trained with method '{stored_method}', this run uses '{method}'"
    diff = config_differences(stored_config, config, unused=get_method(method).unused_config)
    if diff:
        return f"{where} was trained with a different config (differs in {', '.join(diff[:6])})"
    return None


def load_ledger(run_dir: str | Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[str]]:
    """The learner node's ledger of `run_dir`, reconciled with the checkpoints on disk: (learned, pending,
    problems). The checkpoints are the truth: one learned entry per task the newest one knows (its paths
    from the ledger where it has them); a queued entry for a task already learned is dropped. An unreadable
    ledger or manifest is a problem (a message naming the file), and the ledger is rebuilt from the rest."""
    run_dir = Path(run_dir)
    path = run_dir / LEDGER
    problems: list[str] = []
    learned: list[dict[str, Any]] = []
    pending: list[dict[str, Any]] = []
    if path.is_file():
        try:
            data = json.loads(path.read_text())
            if data.get("format") != LEDGER_FORMAT:
                raise ValueError(f"format is {data.get('format')!r}")
            learned, pending = list(data["learned"]), list(data["pending"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            problems.append(f"{path} is unreadable ({exc}): rebuilt from the checkpoints")
    done = completed_checkpoints(run_dir)
    tasks: list[dict[str, Any]] = []
    if done:
        try:
            tasks = read_manifest(done[max(done)])["tasks"]
        except (OSError, ValueError, KeyError) as exc:
            problems.append(f"cannot read {done[max(done)]}/{MANIFEST}: {exc}")
    by_position = {e.get("position"): e for e in learned if isinstance(e, dict)}
    reconciled = []
    for k, task in enumerate(tasks):
        entry = by_position.get(k) or {"position": k, "paths": [], "source": "checkpoint"}
        entry.update(position=k, spec=task["spec"], checkpoint=str(done.get(k, done[max(done)])))
        reconciled.append(entry)
    known = [e["spec"] for e in reconciled]
    return reconciled, [e for e in pending if isinstance(e, dict) and e.get("spec") not in known], problems


def save_ledger(run_dir: str | Path, learned: list[dict[str, Any]], pending: list[dict[str, Any]]) -> Path:
    """Write the ledger atomically; raises OSError."""
    return write_json_atomic(Path(run_dir) / LEDGER, {"format": LEDGER_FORMAT, "version": 1, "learned": learned,
                                                      "pending": pending})
