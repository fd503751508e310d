"""Evaluating a method after each learned task and assembling its row of the results.

`MethodEvaluator.on_task` is a `ContinualTrainer` task hook: it evaluates the fresh checkpoint on
every task learned so far (row i of R) and stores the row in `RUN/evaluations.json`, so a resumed
run does not evaluate a checkpoint twice. `finish` evaluates what is still missing and returns the
method's entry for the results document.

A stored row is reused for the checkpoint it was measured on: the same path, or (a run directory
moved or copied elsewhere) the same manifest, by its SHA-256 digest (`manifest_sha256` in the row;
a manifest holds the config, the datasets' fingerprints and the training history of its weights).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from cugro_ros.core.cugro.checkpoint import read_manifest
from cugro_ros.core.cugro.config import ActingConfig, CuGROConfig, EvaluationConfig
from cugro_ros.core.cugro.evaluation import evaluate_checkpoint
from cugro_ros.core.cugro.manifest import MANIFEST
from cugro_ros.core.evaluation.report import method_result, write_json
from cugro_ros.core.profiles import build_dataclass
from cugro_ros.core.progress import ProgressLog, is_main_process

EVALUATIONS = "evaluations.json"


def _settings_key(settings: Any) -> str | None:
    """The evaluation and acting settings as this version reads them (a field added since they were stored
    has its default, which is what they were evaluated with), as a canonical JSON string; None if unreadable."""
    if isinstance(settings, str):
        try:
            settings = json.loads(settings)
        except json.JSONDecodeError:
            return None
    if not isinstance(settings, dict):
        return None
    try:
        full = {"evaluation": asdict(build_dataclass(EvaluationConfig, settings.get("evaluation"), EVALUATIONS)),
                "acting": asdict(build_dataclass(ActingConfig, settings.get("acting"), EVALUATIONS))}
    except ValueError:
        return None
    return json.dumps(full, sort_keys=True)


def manifest_digest(checkpoint: str | os.PathLike) -> str | None:
    """SHA-256 of a checkpoint's manifest (what identifies it wherever its directory lies); None if unreadable."""
    try:
        return hashlib.sha256((Path(checkpoint) / MANIFEST).read_bytes()).hexdigest()
    except OSError:
        return None


def _measured_on(row: dict[str, Any], checkpoint: str | os.PathLike, digest: str | None) -> bool:
    """Whether a stored row was measured on this checkpoint: by manifest digest where both have one, by path
    for rows written before the digest existed."""
    if row.get("manifest_sha256") and digest:
        return row["manifest_sha256"] == digest
    return row.get("checkpoint") == str(checkpoint)


class MethodEvaluator:
    def __init__(self, method: str, run_dir: str | os.PathLike, num_tasks: int, config: CuGROConfig,
                 log: ProgressLog | None = None, datasets: Sequence[Any] = ()):
        self.method, self.run_dir, self.num_tasks = method, Path(run_dir), num_tasks
        self.config = config
        self.log = log or ProgressLog(enabled=False)
        self.datasets = datasets
        self.rows: dict[int, dict[str, Any]] = {}
        self._config_key = _settings_key({"evaluation": config.to_dict()["evaluation"],
                                          "acting": config.to_dict()["acting"]})
        path = self.run_dir / EVALUATIONS
        if path.is_file():
            stored = json.loads(path.read_text())
            if _settings_key(stored.get("settings")) == self._config_key:   # other settings: evaluate again
                self.rows = {int(k): v for k, v in stored.get("rows", {}).items()}

    def evaluate(self, position: int, path: str | os.PathLike) -> dict[str, Any]:
        stored = self.rows.get(position)
        digest = manifest_digest(path)
        if stored is not None and _measured_on(stored, path, digest):
            if stored.get("checkpoint") != str(path) or stored.get("manifest_sha256") != digest:
                self.rows[position] = {**stored, "checkpoint": str(path), "manifest_sha256": digest}
                self._write()
            return self.rows[position]
        ev = self.config.evaluation
        # every acting setting of the run's config, so that a field added to ActingConfig is never left out
        row = evaluate_checkpoint(path, ev.episodes, ev.seed, ev.deterministic, **asdict(self.config.acting))
        row["manifest_sha256"] = digest
        self.rows[position] = row
        shown = " ".join(f"{s:.3f}" if s is not None else f"{r:.1f}" for s, r in zip(row["scores"], row["returns"],
                                                                                      strict=True))
        self.log.info(f"[{self.method}] after task {position}: scores {shown} ({sum(row['seconds']):.1f} s)")
        for j, (score, ret) in enumerate(zip(row["scores"], row["returns"], strict=True)):   # a score-matrix row
            if score is not None:
                self.log.scalar(f"eval/task_{j:02d}/score", score, position)
            self.log.scalar(f"eval/task_{j:02d}/return", ret, position)
        self._write()
        return row

    def _write(self) -> None:
        if is_main_process():
            write_json(self.run_dir / EVALUATIONS, {"settings": self._config_key,
                                                    "rows": {str(k): v for k, v in sorted(self.rows.items())}})

    def on_task(self, position: int, path: Path, learner=None) -> None:
        self.evaluate(position, path)

    def finish(self, checkpoints: Sequence[str | os.PathLike], write: bool = True) -> dict[str, Any]:
        """Evaluate any checkpoint still missing; the method's results entry (and RUN/results.json)."""
        checkpoints = [Path(c) for c in checkpoints]
        for c in checkpoints:
            position = int(c.name.split("_")[1])
            self.evaluate(position, c)
        history = read_manifest(checkpoints[-1])["history"] if checkpoints else []
        entry = method_result(self.method, self.num_tasks, self.rows, history, [str(c) for c in checkpoints])
        if write and is_main_process():
            from cugro_ros.core.evaluation.report import results_document

            doc = results_document({self.method: entry}, [d.spec.to_dict() for d in self.datasets],
                                   [dataset_summary(d) for d in self.datasets], self.config.to_dict(),
                                   self.config.evaluation.episodes, self.config.evaluation.seed)
            write_json(self.run_dir / "results.json", doc)
        return entry


def dataset_summary(dataset, path: str | os.PathLike | None = None) -> dict[str, Any]:
    return {"task": dataset.spec.to_dict(), "path": None if path is None else str(path),
            "transitions": len(dataset), "behavior_return": dataset.behavior_return,
            "random_return": dataset.random_return}
