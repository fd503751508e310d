"""The simulator node's parameters and the task sequence they give, ROS-free: `SimulatorParams` (declared by
ros/nodes/simulator.py through ros/parameters.py; its table in docs/interfaces.md is generated from it) and
`check_params`, the one judgement of the start-up values and of every set request. A refusal names the
parameter.

With a `task_file`, the family parameters show the file's sequence (its family, its number of tasks, its
sample seed), so that `ros2 param get` tells what is in effect; a request that gives one of them another
value is refused, since it would have no effect.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from cugro_ros.core.parameter_spec import InEffect, param
from cugro_ros.core.profiles import ConfigError, config_dirs
from cugro_ros.core.task_sequence import family_sequence, load_task_file, resolve_task_file
from cugro_ros.core.tasks import DEFAULT_HORIZON, TaskSpec, TaskSpecError

MODES = ("lockstep", "realtime")
# Parameters that define the task sequence; changing one rebuilds it (and restarts the task).
SEQUENCE_PARAMS = ("task_file", "family", "num_tasks", "sample_seed", "horizon")
# What the family parameters define; with a task file they show the file's sequence.
FAMILY_PARAMS = ("family", "num_tasks", "sample_seed")
# Parameters whose change restarts the simulation of the current task.
RESTART_PARAMS = (*SEQUENCE_PARAMS, "task_index", "seed")
_RESTARTS = "; setting it restarts the task"


@dataclasses.dataclass(frozen=True)
class SimulatorParams:
    mode: str = param("lockstep", "lockstep: one env step per received action; realtime: a timer steps at rate_hz, "
                      "holding the last action", choices=MODES)
    rate_hz: float = param(50.0, "realtime mode: env steps per wall-clock second", bounds=(0.1, 10000.0))
    task_file: str = param("", "YAML task sequence (config/tasks_*.yaml): absolute, relative to the working "
                           "directory, or a file name in the package's config/; '': family/num_tasks/sample_seed"
                           + _RESTARTS)
    family: str = param("halfcheetah_vel", "task family; with a task_file: the file's ('' for several)" + _RESTARTS,
                        constraint="a task family (`cugro tasks` lists them)")
    num_tasks: int = param(0, "tasks of the family; 0: its whole reference list (required >= 1 with sample_seed); "
                           "with a task_file: the file's" + _RESTARTS, bounds=(0, 10000))
    sample_seed: int = param(-1, "-1: the family's reference tasks; >= 0: num_tasks tasks sampled with this seed; "
                             "with a task_file: the file's" + _RESTARTS, bounds=(-1, 2**31 - 1))
    horizon: int = param(0, "episode length limit of every task; 0: as the task file / family says "
                         f"({DEFAULT_HORIZON} by default)" + _RESTARTS, bounds=(0, 10**9))
    task_index: int = param(0, "the current task of the sequence; setting it switches task", bounds=(0, 10**6),
                            constraint="below the sequence's length")
    seed: int = param(0, "episode e of a task is reset with seed + e" + _RESTARTS, bounds=(0, 2**31 - 1))
    clip_actions: bool = param(False, "clip out-of-bounds actions to the bounds instead of rejecting them (wrong "
                               "length and NaN/inf are always rejected)")
    switch_settle_s: float = param(0.25, "after a task switch or reset: seconds during which arriving actions are "
                                   "dropped as stale before the new task's first observation goes out",
                                   bounds=(0.0, 10.0))
    publish_clock: bool = param(True, "publish simulated time on /clock")
    diagnostics_period_s: float = param(1.0, "seconds between /diagnostics reports", bounds=(0.01, 3600.0),
                                        read_only=True)


def _family_sequence(p: SimulatorParams) -> list[TaskSpec]:
    try:
        return family_sequence(p.family, p.num_tasks or None, None if p.sample_seed < 0 else p.sample_seed,
                               DEFAULT_HORIZON)
    except TaskSpecError as exc:
        raise ConfigError(f"family/num_tasks/sample_seed: {exc}") from None


def _task_file(p: SimulatorParams) -> tuple[list[TaskSpec], dict[str, Any]]:
    """The file's sequence and the family parameters that describe it."""
    import yaml

    try:
        path = resolve_task_file(p.task_file, [str(d) for d in config_dirs()])
        tasks = load_task_file(path)
        with open(path, encoding="utf-8") as f:
            sample_seed = yaml.safe_load(f).get("sample_seed")    # the generator form's (loaded fine just now)
    except TaskSpecError as exc:
        raise ConfigError(f"task_file: {exc}") from None
    families = {t.family for t in tasks}
    return tasks, {"family": families.pop() if len(families) == 1 else "", "num_tasks": len(tasks),
                   "sample_seed": -1 if sample_seed is None else sample_seed}


def check_params(p: SimulatorParams, changed: frozenset[str] = frozenset()) -> InEffect[list[TaskSpec]]:
    """The task sequence the parameters give, and with a task file the family parameters as it has them;
    ConfigError naming the parameter. `changed`: the parameters a request (or the start-up) gave."""
    in_effect: dict[str, Any] = {}
    if not p.task_file:
        tasks = _family_sequence(p)
    else:
        tasks, in_effect = _task_file(p)
        contradicted = [f"{k}={getattr(p, k)!r}" for k in FAMILY_PARAMS if k in changed
                        and getattr(p, k) != in_effect[k]]
        if contradicted:
            _family_sequence(p)      # an invalid value is refused as such first
            raise ConfigError(f"{', '.join(contradicted)} has no effect while task_file is set ('{p.task_file}' "
                              f"gives {', '.join(f'{k}={in_effect[k]!r}' for k in FAMILY_PARAMS)}); set task_file "
                              "to '' first (or in the same request)")
    if p.horizon > 0:
        tasks = [dataclasses.replace(t, horizon=p.horizon) for t in tasks]
    if p.task_index >= len(tasks):
        raise ConfigError(f"task_index {p.task_index} is outside the task sequence (0..{len(tasks) - 1}); "
                          "set task_index together with (or before) a shorter sequence")
    return InEffect(in_effect, tasks)
