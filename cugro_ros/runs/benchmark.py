"""The continual benchmark: one task sequence, every method on the same datasets, one results file.

One run (`run_benchmark`):

    OUT/datasets/            the collected datasets (reused when present, or --datasets DIR)
    OUT/<method>/task_NN/    each method's checkpoints (resumable), evaluations.json, results.json
    OUT/results.json         all methods (docs/results-schema.md); a run with fewer --methods keeps the
                             other methods already there when tasks, datasets, config and evaluation match
    OUT/scores_<method>.png  OUT/final_scores.png   OUT/table.txt

Several seeds (`run_seeds`): one run per (collection seed C, learner seed S), then the aggregate:

    OUT/collect_C/datasets/  datasets collected with base seed C (or --datasets DIR for one C)
    OUT/collect_C/seed_S/    one run as above, learner config seed = S (datasets not copied)
    OUT/aggregate.json       mean, std and 95% interval per metric and method (evaluation/aggregate.py)
    OUT/final_scores.png     mean final scores with 95% intervals; OUT/scores_<method>.png mean matrices
    OUT/table.txt            the aggregate table
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cugro_ros.core.cugro.config import CuGROConfig
from cugro_ros.core.cugro.datasets import find_task_datasets
from cugro_ros.core.cugro.methods import Method
from cugro_ros.core.data import DatasetError
from cugro_ros.core.evaluation.aggregate import aggregate, format_aggregate_table, plot_aggregate
from cugro_ros.core.evaluation.report import format_table, plot_results, results_document, write_json
from cugro_ros.core.files import json_file, read_json
from cugro_ros.core.progress import ProgressLog
from cugro_ros.core.tasks import TaskSpec, reference_tasks
from cugro_ros.runs.method_evaluation import MethodEvaluator, dataset_summary
from cugro_ros.runs.trainer import ContinualTrainer


def ensure_datasets(family: str, num_tasks: int, out_dir: Path, collect_profile: str, seed: int, jobs: int,
                    log: ProgressLog, specs: Sequence[TaskSpec] | None = None) -> list[tuple[Path, Any]]:
    """Datasets of the family's first `num_tasks` reference tasks in `out_dir`, collecting the missing ones."""
    from cugro_ros.runs.collect import collect_tasks, load_profile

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
                  seed: int = 0, log: ProgressLog | None = None, tensorboard: bool = True) -> dict[str, Any]:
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
        # read at each write, not once: one process per method into one run directory must not drop the other's
        doc["methods"] = {**kept_methods(out / "results.json", doc, log), **doc["methods"]}
        write_json(out / "results.json", doc)
        return doc

    for method in methods:
        run_dir = out / method.name
        evaluator = MethodEvaluator(method.name, run_dir, num_tasks, config, log, datasets)
        trainer = ContinualTrainer(config, method, run_dir, log, final=True, tensorboard=tensorboard)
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


_SAME_RUN_KEYS = ("format", "tasks", "datasets", "config", "evaluation", "family")


def kept_methods(path: Path, doc: Mapping[str, Any], log: ProgressLog) -> dict[str, Any]:
    """The methods of an earlier results.json at `path` when that file is of the same run (tasks, datasets,
    config, evaluation): kept until this run replaces them, so a method trained by another process, or not
    yet finished by this one, stays. Of another run: none, and the log says which keys differ (each
    method's own OUT/<method>/results.json stays)."""
    if json_file(path) is None:
        return {}
    try:
        old = read_json(path)   # results.json, or results.json.gz (as the results archive stores it)
    except (OSError, ValueError) as e:
        log.info(f"{path}: not readable ({e}); its methods are not kept (each has OUT/<method>/results.json)")
        return {}
    methods = old.get("methods") if isinstance(old, dict) else None
    if not isinstance(methods, dict) or not methods:
        return {}
    new = json.loads(json.dumps(doc))   # compare as written (tuples become lists)
    differ = [k for k in _SAME_RUN_KEYS if old.get(k) != new.get(k)]
    if differ:
        dropped = [k for k in methods if k not in new["methods"]]
        if dropped:   # once: the file written next is this run's
            log.info(f"{path}: method(s) {', '.join(dropped)} ran with a different {', '.join(differ)}; not "
                     f"kept in the new results.json (each has its own OUT/<method>/results.json)")
        return {}
    return methods


def run_label(collect_seed: int, seed: int) -> str:
    return f"collect_{collect_seed}/seed_{seed}"


def run_seeds(family: str, num_tasks: int, config: CuGROConfig, methods: Sequence[Method],
              out_dir: str | os.PathLike, seeds: Sequence[int], collect_seeds: Sequence[int] = (0,),
              datasets_dir: str | os.PathLike | None = None, collect_profile: str = "cpu", collect_jobs: int = 1,
              log: ProgressLog | None = None, train: bool = True, tensorboard: bool = True) -> dict[str, Any]:
    """Every method for every (collection seed, learner seed); the aggregate of the runs that finished.

    Resumable as one run is; `train=False` only aggregates the runs already on disk (one process per
    seed can run the same OUT in parallel, each with its own --seeds, then one aggregates).
    """
    log = log or ProgressLog()
    out = Path(out_dir)
    if datasets_dir is not None and len(collect_seeds) != 1:
        raise ValueError("--datasets gives the datasets of one collection seed: pass a single --collect-seeds")
    docs: dict[str, dict[str, Any]] = {}
    seeds_of: dict[str, dict[str, int]] = {}
    for c in collect_seeds:
        data = Path(datasets_dir) if datasets_dir is not None else out / f"collect_{c}" / "datasets"
        if train and datasets_dir is None:
            ensure_datasets(family, num_tasks, data, collect_profile, c, collect_jobs, log)
        for s in seeds:
            label = run_label(c, s)
            run_dir = out / label
            if train:
                log.info(f"=== {family}: run {label} ({len(methods)} method(s))")
                docs[label] = run_benchmark(family, num_tasks, config.replace(seed=s), methods, run_dir, data,
                                            collect_profile, collect_jobs, c, log, tensorboard)
            elif json_file(run_dir / "results.json") is not None:   # or results.json.gz (copied from the archive)
                docs[label] = read_json(run_dir / "results.json")
            else:
                log.info(f"run {label}: no results.json yet, left out of the aggregate")
                continue
            seeds_of[label] = {"collect_seed": c, "seed": s}
    if not docs:
        raise DatasetError(f"no finished runs under {out} for seeds {list(seeds)}")
    doc = aggregate(docs, seeds_of)
    write_json(out / "aggregate.json", doc)
    plot_aggregate(doc, out)
    (out / "table.txt").write_text(format_aggregate_table(doc) + "\n")
    return doc
