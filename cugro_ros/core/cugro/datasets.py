"""Reading the per-task datasets the learner trains on (MCAP files, or .npz of `cugro dataset export`)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from cugro_ros.core.data import Dataset, DatasetError, read_dataset

DATASET_SUFFIXES = (".mcap", ".npz")


def load_task_dataset(path: str | os.PathLike) -> Dataset:
    """One task's dataset: an .mcap file, a directory of .mcap files (one task, concatenated in name
    order) or an .npz file written by `cugro dataset export`."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise DatasetError(f"{path}: directory holds no .mcap dataset files")
        return read_dataset(files)
    if not path.is_file():
        raise DatasetError(f"{path}: dataset file does not exist")
    if path.suffix == ".mcap":
        return read_dataset([path])
    if path.suffix == ".npz":
        from cugro_ros.core.data.npz import read_npz

        return read_npz(path)
    raise DatasetError(f"{path}: unknown dataset file type '{path.suffix}' (expected .mcap or .npz)")


def load_sequence(paths: Sequence[str | os.PathLike]) -> list[Dataset]:
    """Datasets in the given order (one per task); checks they are one family with matching dimensions."""
    datasets = [load_task_dataset(p) for p in paths]
    if datasets:
        first, first_path = datasets[0], paths[0]
        for d, p in zip(datasets[1:], paths[1:], strict=True):
            if d.spec.family != first.spec.family:
                raise DatasetError(f"{p}: task family {d.spec.family} differs from {first_path} ({first.spec.family})")
            if (d.obs_dim, d.act_dim) != (first.obs_dim, first.act_dim):
                raise DatasetError(f"{p}: obs/action dims {d.obs_dim}/{d.act_dim} differ from {first_path} "
                                   f"({first.obs_dim}/{first.act_dim})")
    return datasets


def find_task_datasets(directory: str | os.PathLike, family: str, num_tasks: int) -> list[tuple[Path, Dataset]]:
    """(file, dataset) of `family` in `directory`, one per task index 0..num_tasks-1 (by their specs)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise DatasetError(f"{directory}: dataset directory does not exist")
    by_index: dict[int, tuple[Path, Dataset]] = {}
    for file in sorted(p for p in directory.iterdir() if p.suffix in DATASET_SUFFIXES and not p.name.startswith(".")):
        d = load_task_dataset(file)
        if d.spec.family == family and d.spec.index < num_tasks:
            if d.spec.index in by_index:
                raise DatasetError(f"{directory}: two datasets for task {d.spec.index}: "
                                   f"{by_index[d.spec.index][0]} and {file}")
            by_index[d.spec.index] = (file, d)
    missing = [k for k in range(num_tasks) if k not in by_index]
    if missing:
        raise DatasetError(f"{directory}: no {family} dataset for task index(es) {missing}")
    return [by_index[k] for k in range(num_tasks)]
