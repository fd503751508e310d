"""Task sequences: an ordered list of `TaskSpec`s from a YAML file or from a family generator.

A task file (config/tasks_*.yaml) has one of two forms; both may set a default `family` and
`horizon` at the top level.

Explicit list (index = position; an entry may override `family`/`horizon`, and may carry
`index`, which must then equal its position, and `env_id`, which must match the family)::

    family: halfcheetah_vel
    horizon: 200
    tasks:
      - params: {goal_velocity: 0.075}
      - params: {goal_velocity: 0.45}

Generator (the family's reference list, or `num_tasks` specs sampled with `sample_seed`)::

    family: walker_params
    num_tasks: 5
    sample_seed: 3      # omit or null: the family's reference list

`family` may also define a family that is not built in (core/families/definition.py has the form);
each task's params are then passed to its env's constructor::

    family: {name: my_pendulum, env_id: Pendulum-v1}
    horizon: 100
    tasks:
      - params: {g: 9.81}
      - params: {g: 5.0}

Every error is a `TaskSpecError` whose message names the file and the offending entry/field.
This module is ROS-free; the simulator node resolves relative file names against the working
directory and the package's config directories.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any

from cugro_ros.core.files import read_yaml
from cugro_ros.core.tasks import (
    DEFAULT_HORIZON,
    TaskSpec,
    TaskSpecError,
    check_int,
    reference_tasks,
    resolve_family,
    sample_tasks,
)

_TOP_LEVEL_KEYS = {"family", "horizon", "tasks", "num_tasks", "sample_seed", "description"}
_ENTRY_KEYS = {"family", "index", "params", "horizon", "env_id"}


def family_sequence(family: str | dict, num_tasks: int | None = None, sample_seed: int | None = None,
                    horizon: int = DEFAULT_HORIZON) -> list[TaskSpec]:
    """The family's reference tasks (first `num_tasks`), or `num_tasks` sampled with `sample_seed`."""
    fam = resolve_family(family)
    if sample_seed is None:
        return reference_tasks(fam, num_tasks, horizon)
    if num_tasks is None:
        raise TaskSpecError("num_tasks is required when sample_seed is given")
    return sample_tasks(fam, check_int(num_tasks, "num_tasks", 1), check_int(sample_seed, "sample_seed", 0), horizon)


def parse_task_sequence(data: Any, source: str = "<task file>") -> list[TaskSpec]:
    """Build the sequence from a parsed YAML document; `source` names it in error messages."""
    if not isinstance(data, dict):
        raise TaskSpecError(f"{source}: a task file must be a mapping, got {type(data).__name__}")
    unknown = set(data) - _TOP_LEVEL_KEYS
    if unknown:
        raise TaskSpecError(f"{source}: unknown top-level key(s) {sorted(unknown)}; known: {sorted(_TOP_LEVEL_KEYS)}")
    horizon = check_int(data.get("horizon", DEFAULT_HORIZON), f"{source}: horizon", 1)
    family = data.get("family")
    if family is not None:
        family = resolve_family(family, f"{source}: family")
    if "tasks" in data:
        if "num_tasks" in data or "sample_seed" in data:
            raise TaskSpecError(f"{source}: give either 'tasks' or 'num_tasks'/'sample_seed', not both")
        entries = data["tasks"]
        if not isinstance(entries, list) or not entries:
            raise TaskSpecError(f"{source}: 'tasks' must be a non-empty list")
        return [_parse_entry(entry, i, family, horizon, f"{source}: tasks[{i}]") for i, entry in enumerate(entries)]
    if family is None:
        raise TaskSpecError(f"{source}: needs 'tasks' (a list) or 'family' (with optional num_tasks/sample_seed)")
    num_tasks = data.get("num_tasks")
    if num_tasks is not None:
        check_int(num_tasks, f"{source}: num_tasks", 1)
    sample_seed = data.get("sample_seed")
    try:
        return family_sequence(family, num_tasks, sample_seed, horizon)
    except TaskSpecError as exc:
        raise TaskSpecError(f"{source}: {exc}") from None


def _parse_entry(entry: Any, position: int, family: Any, horizon: int, where: str) -> TaskSpec:
    if not isinstance(entry, dict):
        raise TaskSpecError(f"{where} must be a mapping, got {type(entry).__name__}")
    unknown = set(entry) - _ENTRY_KEYS
    if unknown:
        raise TaskSpecError(f"{where} has unknown field(s) {sorted(unknown)}; known: {sorted(_ENTRY_KEYS)}")
    index = entry.get("index", position)
    if index != position:
        raise TaskSpecError(f"{where}.index is {index!r}, but the entry is at position {position}")
    fam = resolve_family(entry["family"], f"{where}.family") if "family" in entry else family
    if fam is None:
        raise TaskSpecError(f"{where} has no 'family' (and the file sets no default)")
    try:
        return TaskSpec(fam.name, position, dict(entry.get("params") or {}), entry.get("horizon", horizon),
                        entry.get("env_id", ""), fam.definition)
    except TaskSpecError as exc:
        raise TaskSpecError(f"{where}: {exc}") from None


def load_task_file(path: str | os.PathLike) -> list[TaskSpec]:
    """Read a task file (YAML, safe loader); errors name the file and entry."""
    path = os.fspath(path)
    return parse_task_sequence(read_yaml(path, "task file", TaskSpecError), f"task file '{path}'")


def resolve_task_file(name: str, search_dirs: Iterable[str | os.PathLike]) -> str:
    """`name` if absolute or found relative to the working directory, else the first match in `search_dirs`."""
    if os.path.isabs(name) or os.path.exists(name):
        return os.path.abspath(name) if os.path.exists(name) else name
    tried = [os.path.abspath(name)]
    for directory in search_dirs:
        candidate = os.path.join(os.fspath(directory), name)
        tried.append(candidate)
        if os.path.exists(candidate):
            return candidate
    raise TaskSpecError(f"task file '{name}' not found; looked in: {tried}")
