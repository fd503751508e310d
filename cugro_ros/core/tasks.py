"""Task specs and their envs: `TaskSpec`, sampling and reference lists, `make_env`.

A `TaskSpec` is a small JSON-serialisable value; every dataset and checkpoint stores the specs
it came from. A spec of a family that is not built in carries the family's definition, so that
it can build its env again wherever it is read. The families live in core/families/.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from cugro_ros.core.families.family import MAX_TASKS, TaskFamily
from cugro_ros.core.families.params import TaskSpecError, check_int
from cugro_ros.core.families.registry import builtin_families, family_of, get_family, known_families, resolve_family

__all__ = ["DEFAULT_HORIZON", "MAX_TASKS", "TaskFamily", "TaskSpec", "TaskSpecError", "action_bounds",
           "builtin_families", "check_int", "env_dims", "family_of", "get_family", "known_families", "make_env",
           "reference_tasks", "resolve_family", "sample_tasks", "validate_spec"]

DEFAULT_HORIZON = 200
_log = logging.getLogger(__name__)


def _mujoco_warning(message: str) -> None:
    # gymnasium's v5 XML files use `settotalmass`, which MuJoCo 4 flags as deprecated at every
    # compile; by default MuJoCo prints it and appends it to MUJOCO_LOG.TXT in the cwd.
    if "settotalmass" in message:
        _log.debug("mujoco: %s", message)
    else:
        _log.warning("mujoco: %s", message)


def _prepare_mujoco(env_id: str) -> None:
    """Route MuJoCo's warnings to logging before the first MuJoCo env is built.

    MuJoCo is imported here, not with this module: a task spec is read by every node, and only those
    that build an env need MuJoCo's native modules (0.1 s of a node's start; the recorder, the learner
    node and the policy never load them).
    """
    global _mujoco_prepared
    if _mujoco_prepared or not env_id:
        return
    try:
        entry = str(gym.spec(env_id).entry_point)
    except gym.error.Error:
        return
    if "mujoco" in entry:
        _name_glfw_library()
        import mujoco

        mujoco.set_mju_user_warning(_mujoco_warning)
        _mujoco_prepared = True


def _name_glfw_library() -> None:
    """Point pyGLFW at the library its wheel ships, unless the user named one.

    gymnasium's MuJoCo envs import glfw (for rendering, which the suite never does). Left to search,
    pyGLFW checks each candidate library's version in a child `python -c` process; a Ctrl-C to the process
    group at that moment (`ros2 launch` stopping during a node's start-up) kills the child, no library
    passes, and the import fails: "Failed to load GLFW3 shared library" (seen in CI).
    """
    import importlib.util
    import os

    if os.environ.get("PYGLFW_LIBRARY"):
        return
    spec = importlib.util.find_spec("glfw")
    for directory in (spec.submodule_search_locations or []) if spec is not None else []:
        variant = "wayland" if os.environ.get("XDG_SESSION_TYPE") == "wayland" else "x11"
        bundled = os.path.join(directory, variant, "libglfw.so")
        if os.path.isfile(bundled):
            os.environ["PYGLFW_LIBRARY"] = bundled
            return


_mujoco_prepared = False
_SPEC_FIELDS = {"family", "index", "params", "horizon", "env_id", "definition"}


@dataclass(frozen=True)
class TaskSpec:
    """One task: which family, its index in a sequence, its parameters and horizon.

    `params` maps parameter names to floats or lists of floats (a defined family's: any constructor
    keywords). The env id is derived from the family but stored so that a file describes itself;
    `definition` is the family's definition when it is not built in (filled in from the registry).
    """

    family: str
    index: int
    params: dict[str, Any] = field(default_factory=dict)
    horizon: int = DEFAULT_HORIZON
    env_id: str = ""
    definition: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        family = family_of(self.family, self.definition)
        if self.definition is None and family.definition is not None:
            object.__setattr__(self, "definition", family.definition)
        if not self.env_id:
            object.__setattr__(self, "env_id", family.env_id)
        validate_spec(self)

    @property
    def task_family(self) -> TaskFamily:
        return family_of(self.family, self.definition)

    def to_dict(self) -> dict[str, Any]:
        data = {
            "family": self.family,
            "index": self.index,
            "params": _canonical_params(self.params),
            "horizon": self.horizon,
            "env_id": self.env_id,
        }
        if self.definition is not None:
            data["definition"] = json.loads(json.dumps(self.definition))
        return data

    def to_json(self) -> str:
        # Python's float repr round-trips exactly, so from_json(to_json(s)) == s.
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_dict(cls, data: Any) -> TaskSpec:
        if not isinstance(data, dict):
            raise TaskSpecError(f"task spec must be a JSON object, got {type(data).__name__}")
        unknown = set(data) - _SPEC_FIELDS
        if unknown:
            raise TaskSpecError(f"task spec has unknown field(s): {sorted(unknown)}")
        for name in ("family", "index"):
            if name not in data:
                raise TaskSpecError(f"task spec is missing field '{name}'")
        return cls(
            family=data["family"],
            index=data["index"],
            params=data.get("params", {}),
            horizon=data.get("horizon", DEFAULT_HORIZON),
            env_id=data.get("env_id", ""),
            definition=data.get("definition"),
        )

    @classmethod
    def from_json(cls, text: str) -> TaskSpec:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise TaskSpecError(f"task spec is not valid JSON: {exc}") from exc
        return cls.from_dict(data)

    def describe(self) -> str:
        shown = {k: v for k, v in self.params.items() if not isinstance(v, list)}
        return f"{self.family}[{self.index}] {shown}" if shown else f"{self.family}[{self.index}]"


def _canonical_params(params: dict[str, Any]) -> dict[str, Any]:
    return {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in sorted(params.items())}


def validate_spec(spec: TaskSpec) -> None:
    family = family_of(spec.family, spec.definition)
    if isinstance(spec.index, bool) or not isinstance(spec.index, int) or spec.index < 0:
        raise TaskSpecError(f"task spec field 'index' must be a non-negative integer, got {spec.index!r}")
    if isinstance(spec.horizon, bool) or not isinstance(spec.horizon, int) or spec.horizon < 1:
        raise TaskSpecError(f"task spec field 'horizon' must be a positive integer, got {spec.horizon!r}")
    if spec.env_id != family.env_id:
        raise TaskSpecError(f"task spec field 'env_id' is '{spec.env_id}', family {spec.family} uses '{family.env_id}'")
    family.check_params(spec.params)


def _specs(family: TaskFamily, params: list[dict[str, Any]], horizon: int) -> list[TaskSpec]:
    return [TaskSpec(family.name, i, p, horizon, definition=family.definition) for i, p in enumerate(params)]


def sample_tasks(family: str | dict | TaskFamily, n: int, seed: int,
                 horizon: int = DEFAULT_HORIZON) -> list[TaskSpec]:
    """`n` specs of `family` (a name, a definition or a family) drawn with `seed`: the same seed, the same tasks."""
    fam = resolve_family(family)
    return _specs(fam, fam.sample_params(n, seed), horizon)


def reference_tasks(family: str | dict | TaskFamily, n: int | None = None,
                    horizon: int = DEFAULT_HORIZON) -> list[TaskSpec]:
    """The family's explicit task list (first `n`)."""
    fam = resolve_family(family)
    return _specs(fam, fam.reference_params(n), horizon)


# --------------------------------------------------------------------------------------------
# Environments


class TaskRewardWrapper(gym.Wrapper):
    """Replaces the env's reward with the family's task reward; keeps the env's own in info."""

    def __init__(self, env: gym.Env, spec: TaskSpec):
        super().__init__(env)
        self.task = spec
        self._reward = spec.task_family.reward

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, env_reward=env_reward)
        reward = float(self._reward(np.asarray(action, dtype=np.float64), info, float(env_reward), self.task.params))
        return obs, reward, terminated, truncated, info


def _no_env(family: TaskFamily) -> TaskSpecError:
    return TaskSpecError(f"family {family.name} describes a robot: it has no env to simulate or evaluate in "
                         "(its data come from recordings)")


def _gym_make(family: TaskFamily, spec: TaskSpec, arguments: dict[str, Any]) -> gym.Env:
    where = f"family {family.name}: env_id '{spec.env_id}'"
    try:
        return gym.make(spec.env_id, max_episode_steps=spec.horizon, **arguments)
    except ModuleNotFoundError as exc:
        hint = f" (the family comes from {family.source}: install it)" if family.definition else ""
        raise TaskSpecError(f"{where} cannot be made: no module named '{exc.name}'{hint}") from None
    except gym.error.Error as exc:
        raise TaskSpecError(f"{where} cannot be made: {exc} (is the package that registers it installed? "
                            "'module:Id' imports it first)") from None
    except TypeError as exc:
        raise TaskSpecError(f"{where} refused the keyword arguments {sorted(arguments)}: {exc}") from None


def _factory_env(family: TaskFamily, spec: TaskSpec, arguments: dict[str, Any]) -> gym.Env:
    factory = family.env_factory
    factory = factory.resolve() if hasattr(factory, "resolve") else factory
    where = f"family {family.name}: env_factory"
    try:
        env = factory(**arguments)
    except TypeError as exc:
        raise TaskSpecError(f"{where} refused the keyword arguments {sorted(arguments)}: {exc}") from None
    if not isinstance(env, gym.Env):
        raise TaskSpecError(f"{where} returned {type(env).__name__}, not a gymnasium.Env")
    return gym.wrappers.TimeLimit(env, max_episode_steps=spec.horizon)


def _check_spaces(env: gym.Env, family: TaskFamily) -> None:
    for what, space in (("observation", env.observation_space), ("action", env.action_space)):
        if not isinstance(space, gym.spaces.Box):
            raise TaskSpecError(f"family {family.name}: its env's {what} space is {space}; the suite learns "
                                "from Box observations and continuous (Box) actions")
    low, high = env.action_space.low, env.action_space.high
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise TaskSpecError(f"family {family.name}: its env's action space {env.action_space} is unbounded; "
                            "the suite needs finite action bounds")


def make_env(spec: TaskSpec, **kwargs: Any) -> gym.Env:
    """A gymnasium env for `spec`: the family's reward and a time limit of `spec.horizon` steps.

    A fresh env is built for each call, so model parameter edits never leak between tasks.
    """
    validate_spec(spec)
    family = spec.task_family
    if family.robot is not None:
        raise _no_env(family)
    if family.register is not None:
        family.register()
    if hasattr(family.reward, "resolve"):
        family.reward.resolve()           # a missing reward module fails here, not at the first step
    params = dict(spec.params) if family.params_to_env else {}
    arguments = {**family.env_kwargs, **params, **kwargs}
    if family.env_factory is not None:
        env = _factory_env(family, spec, arguments)
    else:
        _prepare_mujoco(spec.env_id)
        env = _gym_make(family, spec, arguments)
    if family.configure_env is not None:
        family.configure_env(env, spec.params)
    if family.definition is not None:
        _check_spaces(env, family)
    return TaskRewardWrapper(env, spec)


def step_seconds(spec: TaskSpec, env: gym.Env) -> float:
    """Simulated seconds per step: the env's `dt`, or the family's `step_seconds` for an env without one."""
    family = spec.task_family
    dt = getattr(env.unwrapped, "dt", None)
    if family.step_seconds is not None:
        if dt is not None and abs(float(dt) - family.step_seconds) > 1e-12:
            raise TaskSpecError(f"family {family.name}: step_seconds {family.step_seconds} differs from its "
                                f"env's dt {dt}: leave step_seconds out")
        return family.step_seconds
    if dt is None:
        raise TaskSpecError(f"family {family.name}: its env has no `dt`; give the family step_seconds")
    return float(dt)


def env_dims(spec: TaskSpec) -> tuple[int, int]:
    """(observation dim, action dim) of the task's env (a robot family: its declared sizes)."""
    robot = spec.task_family.robot
    if robot is not None:
        return robot.observation_size, len(robot.action_low)
    env = make_env(spec)
    try:
        return int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape))
    finally:
        env.close()


def action_bounds(spec: TaskSpec) -> tuple[list[float], list[float]]:
    """(low, high) of the task's actions (a robot family: its declared bounds)."""
    robot = spec.task_family.robot
    if robot is not None:
        return list(robot.action_low), list(robot.action_high)
    env = make_env(spec)
    try:
        return env.action_space.low.astype(float).tolist(), env.action_space.high.astype(float).tolist()
    finally:
        env.close()
