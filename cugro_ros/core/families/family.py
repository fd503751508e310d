"""`TaskFamily`: what the tasks of one family share (env, reward, parameters) and how they are drawn."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cugro_ros.core.families.params import (
    Param,
    TaskSpecError,
    check_int,
    check_keyword_value,
    python_int,
)

MAX_TASKS = 10_000       # tasks in one sampled or reference sequence (far past any continual benchmark)
RewardFn = Callable[[np.ndarray, dict, float, dict], float]   # (action, info, env reward, task params) -> reward


def env_reward(action: np.ndarray, info: dict, env_reward: float, params: dict) -> float:
    """The env's own reward, unchanged."""
    return float(env_reward)


@dataclass(frozen=True)
class RobotSpaces:
    """The spaces of a family that has no env (a real robot): its data come from recordings."""

    observation_size: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]


@dataclass(frozen=True)
class TaskFamily:
    """One family of tasks. Built in (core/families/builtin.py, or a project's table named in core/projects.py),
    or defined by a mapping in a task file or a package's entry point (core/families/definition.py);
    `definition` is that mapping, which every spec of the family carries so that a dataset or checkpoint can
    make its env again."""

    name: str
    env_id: str
    params: tuple[Param, ...]
    reward: RewardFn
    reference: tuple[dict[str, Any], ...]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    doc: str = ""
    params_to_env: bool = False                      # the task params are the env's constructor arguments
    register: Callable[[], None] | None = None       # registers env_id with gymnasium (non-MuJoCo envs)
    env_factory: Callable[..., Any] | None = None    # builds the env instead of gymnasium.make(env_id)
    configure_env: Callable[[Any, dict], None] | None = None   # edits a built env for a task's params
    robot: RobotSpaces | None = None                 # no env at all: the spaces a robot's data have
    step_seconds: float | None = None                # simulated seconds per step, for envs with no `dt`
    open_params: bool = False                        # no declared parameters: any constructor keywords
    definition: dict[str, Any] | None = None         # None: built in
    source: str = "built-in"

    def check_params(self, params: Any, where: str = "params") -> None:
        if not isinstance(params, dict):
            raise TaskSpecError(f"task spec field 'params' must be an object, got {type(params).__name__}")
        if self.open_params:
            for name, value in params.items():
                if not isinstance(name, str) or not name.isidentifier():
                    raise TaskSpecError(f"{where} key {name!r} is not a keyword argument name")
                if name in self.env_kwargs:
                    raise TaskSpecError(f"{where}.{name} is also in family {self.name}'s env_kwargs: give it in "
                                        "one place (env_kwargs for every task, params per task)")
                check_keyword_value(value, f"{where}.{name}")
            return
        expected = {p.name for p in self.params}
        missing, unknown = expected - set(params), set(params) - expected
        if missing:
            raise TaskSpecError(f"{where} is missing {sorted(missing)} for family {self.name}")
        if unknown:
            raise TaskSpecError(f"{where} has unknown field(s) {sorted(unknown)} for family {self.name}")
        for p in self.params:
            p.check(params[p.name], where)

    def _count(self, n: Any) -> int:
        # A slice would take 0 or a negative count quietly ([:-1] is all but the last task); a count from a
        # task file or message with no upper bound built specs until the memory ran out (1e8: 24 GB, killed).
        return check_int(python_int(n), f"{self.name}: the number of tasks", 1, MAX_TASKS)

    def sample_params(self, n: int, seed: int) -> list[dict[str, Any]]:
        """`n` parameter sets drawn with `np.random.default_rng(seed)`: the same seed, the same tasks."""
        n = self._count(n)
        seed = check_int(python_int(seed), f"{self.name}: the sample seed", 0)
        if self.open_params:
            raise TaskSpecError(f"family {self.name} declares no parameter ranges to sample from; list its "
                                "tasks, or give the family 'params: {NAME: [LOW, HIGH]}'")
        rng = np.random.default_rng(seed)
        return [{p.name: p.sample(rng) for p in self.params} for _ in range(n)]

    def reference_params(self, n: int | None = None) -> list[dict[str, Any]]:
        """The family's explicit task list (first `n`)."""
        n = None if n is None else self._count(n)
        if not self.reference:
            raise TaskSpecError(f"family {self.name} has no reference tasks; list its tasks in the task file")
        if n is not None and n > len(self.reference):
            raise TaskSpecError(f"{self.name} has {len(self.reference)} reference tasks, asked for {n}")
        return [dict(p) for p in (self.reference if n is None else self.reference[:n])]
