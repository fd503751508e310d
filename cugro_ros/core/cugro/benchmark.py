"""The continual benchmark: one task sequence, every method on the same datasets, one results file.

    OUT/datasets/            the collected datasets (reused when present, or --datasets DIR)
    OUT/<method>/task_NN/    each method's checkpoints (resumable), evaluations.json, results.json
    OUT/results.json         all methods (docs/results-schema.md)
    OUT/scores_<method>.png  OUT/final_scores.png   OUT/table.txt
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cugro_ros.core.cugro.config import CuGROConfig
from cugro_ros.core.cugro.datasets import find_task_datasets
from cugro_ros.core.cugro.loops import ProgressLog
from cugro_ros.core.cugro.methods import Method
from cugro_ros.core.cugro.trainer import ContinualTrainer
from cugro_ros.core.data import DatasetError
from cugro_ros.core.evaluation.continual import MethodEvaluator, dataset_summary
from cugro_ros.core.evaluation.report import format_table, plot_results, results_document, write_json
from cugro_ros.core.tasks import TaskSpec, reference_tasks


def ensure_datasets(family: str, num_tasks: int, out_dir: Path, collect_profile: str, seed: int, jobs: int,
                    log: ProgressLog, specs: Sequence[TaskSpec] | None = None) -> list[tuple[Path, Any]]:
    """Datasets of the family's first `num_tasks` reference tasks in `out_dir`, collecting the missing ones."""
    from cugro_ros.core.collect import collect_tasks, load_profile

    specs = list(specs or reference_tasks(family, num_tasks))
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        return find_task_datasets(out_dir, family, num_tasks)
    except DatasetError:
        pass
    have = set()
    for p in out_dir.iterdir():
        if p.suffix in (".mcap", ".npz") and not p.name.startswith("."):
            try:
                from cugro_ros.core.cugro.datasets import load_task_dataset

                have.add(load_task_dataset(p).spec.index)
            except DatasetError:
                continue
    missing = [s for s in specs if s.index not in have]
    config = load_profile(collect_profile)
    log.info(f"collecting {len(missing)} dataset(s) with profile {collect_profile} ({config.steps} steps each, "
             f"{jobs} job(s)) into {out_dir}")
    collect_tasks(missing, config, seed, out_dir, jobs=jobs,
                  on_done=lambda r: log.info(f"  collected {r['task']}: {r['transitions']} transitions, behavior "
                                             f"return {r['behavior_return']:.1f}, random {r['random_return']:.1f}, "
                                             f"{r['wall_time_s']:.0f} s"))
    return find_task_datasets(out_dir, family, num_tasks)


def run_benchmark(family: str, num_tasks: int, config: CuGROConfig, methods: Sequence[Method],
                  out_dir: str | os.PathLike, datasets_dir: str | os.PathLike | None = None,
                  collect_profile: str = "cpu", collect_jobs: int = 1,
                  seed: int = 0, log: ProgressLog | None = None) -> dict[str, Any]:
    log = log or ProgressLog()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if datasets_dir is not None:
        found = find_task_datasets(datasets_dir, family, num_tasks)
    else:
        found = ensure_datasets(family, num_tasks, out / "datasets", collect_profile, seed, collect_jobs, log)
    paths = [p for p, _ in found]
    datasets = [d for _, d in found]
    for d in datasets:
        log.info(f"task {d.spec.index}: {d.spec.describe()}: {len(d)} transitions, behavior return "
                 f"{d.behavior_return:.1f}, random return {d.random_return:.1f}")
    entries: dict[str, Any] = {}
    summaries = [dataset_summary(d, p) for p, d in found]
    specs = [d.spec.to_dict() for d in datasets]

    def write_doc() -> dict[str, Any]:
        doc = results_document(entries, specs, summaries, config.to_dict(), config.evaluation.episodes,
                               config.evaluation.seed, {"family": family, "profile": config.profile,
                                                        "dataset_files": [str(p) for p in paths],
                                                        "wall_seconds": round(time.perf_counter() - started, 1)})
        write_json(out / "results.json", doc)
        return doc

    for method in methods:
        run_dir = out / method.name
        evaluator = MethodEvaluator(method.name, run_dir, num_tasks, config, log, datasets)
        trainer = ContinualTrainer(config, method, run_dir, log, final=True)
        t0 = time.perf_counter()
        checkpoints = trainer.run(datasets, on_task=evaluator.on_task)
        entries[method.name] = evaluator.finish(checkpoints)
        log.info(f"[{method.name}] finished in {time.perf_counter() - t0:.0f} s: final average "
                 f"{entries[method.name]['final_average']}")
        write_doc()   # partial results survive a later failure
    doc = write_doc()
    plots = plot_results(doc, out)
    table = format_table(doc)
    (out / "table.txt").write_text(table + "\n")
    log.info("plots: " + ", ".join(str(p) for p in plots))
    return doc
