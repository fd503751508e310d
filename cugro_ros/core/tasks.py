"""The task suite: task specs, task families on gymnasium's MuJoCo v5 envs, and `make_env`.

A `TaskSpec` is a small JSON-serialisable value; every dataset and checkpoint stores the specs
it came from. Each family documents its parameter, its reward and its reference task list
(the CuGRO reference code's goals where the paper names them).

Rewards (per step, `a` the action, velocities from the env's own `info`):
- halfcheetah_vel: -|v_x - v_goal| - 0.05 ||a||^2                         (goal in [0, 2])
- hopper_vel:      -4 |v_x - v_goal| - 0.01 ||a||^2 + 1, ends on falling     (goal in [0, 1])
- walker_params:   the standard Walker2d-v5 reward; body_mass, body_inertia, dof_damping and
                   geom_friction are each rescaled element-wise by 1.5^u, u in [-3, 3]
                   (the rand_param_envs convention)
- swimmer_dir:     (v_x, v_y) . (cos d, sin d) - 1e-4 ||a||^2               (d in [0, 2 pi))
- ant_dir:         (v_x, v_y) . (cos d, sin d) - 0.5 ||a||^2 - contact cost + 1, ends on
                   falling; observations exclude contact forces (27-D)     (d in [0, 2 pi))
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

DEFAULT_HORIZON = 200
MAX_TASKS = 10_000       # tasks in one sampled or reference sequence (far past any continual benchmark)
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
    if _mujoco_prepared:
        return
    try:
        entry = str(gym.spec(env_id).entry_point)
    except gym.error.Error:
        return
    if "mujoco" in entry:
        import mujoco

        mujoco.set_mju_user_warning(_mujoco_warning)
        _mujoco_prepared = True


_mujoco_prepared = False


class TaskSpecError(ValueError):
    """A task spec is invalid; the message names the offending field."""


@dataclass(frozen=True)
class TaskSpec:
    """One task: which family, its index in a sequence, its parameters and horizon.

    `params` maps parameter names to floats or lists of floats. The env id is derived from the
    family but stored so that a file describes itself.
    """

    family: str
    index: int
    params: dict[str, Any] = field(default_factory=dict)
    horizon: int = DEFAULT_HORIZON
    env_id: str = ""

    def __post_init__(self) -> None:
        family = get_family(self.family)  # raises on unknown family
        if not self.env_id:
            object.__setattr__(self, "env_id", family.env_id)
        validate_spec(self)

    def to_dict(self) -> dict[str, Any]:
        return {
            "family": self.family,
            "index": self.index,
            "params": _canonical_params(self.params),
            "horizon": self.horizon,
            "env_id": self.env_id,
        }

    def to_json(self) -> str:
        # Python's float repr round-trips exactly, so from_json(to_json(s)) == s.
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_dict(cls, data: Any) -> TaskSpec:
        if not isinstance(data, dict):
            raise TaskSpecError(f"task spec must be a JSON object, got {type(data).__name__}")
        unknown = set(data) - {"family", "index", "params", "horizon", "env_id"}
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


# --------------------------------------------------------------------------------------------
# Families


@dataclass(frozen=True)
class ScalarParam:
    """A float parameter drawn uniformly from [low, high] (`high_open`: [low, high))."""

    name: str
    low: float
    high: float
    high_open: bool = False

    def check(self, value: Any, where: str) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TaskSpecError(f"{where}.{self.name} must be a number, got {type(value).__name__}")
        if not math.isfinite(value):
            raise TaskSpecError(f"{where}.{self.name} must be finite, got {value}")
        above = value >= self.high if self.high_open else value > self.high
        if value < self.low or above:
            bracket = ")" if self.high_open else "]"
            raise TaskSpecError(
                f"{where}.{self.name}={value} is out of range [{self.low}, {self.high}{bracket}"
            )

    def sample(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class VectorParam:
    """A list of `size` floats, each drawn uniformly from [low, high]."""

    name: str
    size: int
    low: float
    high: float

    def check(self, value: Any, where: str) -> None:
        if not isinstance(value, (list, tuple)):
            raise TaskSpecError(f"{where}.{self.name} must be a list, got {type(value).__name__}")
        if len(value) != self.size:
            raise TaskSpecError(f"{where}.{self.name} must have {self.size} entries, got {len(value)}")
        for i, v in enumerate(value):
            ScalarParam(f"{self.name}[{i}]", self.low, self.high).check(v, where)

    def sample(self, rng: np.random.Generator) -> list[float]:
        return [float(x) for x in rng.uniform(self.low, self.high, size=self.size)]


Param = ScalarParam | VectorParam
RewardFn = Callable[[np.ndarray, dict, float, dict], float]


def check_int(value: Any, where: str, low: int, high: int | None = None) -> int:
    """`value` if it is an int (not a bool) in [low, high] (no upper end when None); TaskSpecError naming `where`."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise TaskSpecError(f"{where} must be an integer {bound}, got {value!r}")
    return value


def _python_int(value: Any) -> Any:
    """numpy integers as ints (a count or seed computed in code); anything else unchanged, for check_int."""
    return int(value) if isinstance(value, np.integer) else value


@dataclass(frozen=True)
class TaskFamily:
    name: str
    env_id: str
    params: tuple[Param, ...]
    reward: RewardFn
    reference: tuple[dict[str, Any], ...]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    doc: str = ""
    params_to_env: bool = False                      # the task params are the env's constructor arguments
    register: Callable[[], None] | None = None       # registers env_id with gymnasium (non-MuJoCo envs)

    def spec(self, index: int, params: dict[str, Any], horizon: int = DEFAULT_HORIZON) -> TaskSpec:
        return TaskSpec(self.name, index, dict(params), horizon)

    def _count(self, n: Any) -> int:
        # A slice would take 0 or a negative count quietly ([:-1] is all but the last task); a count from a
        # task file or message with no upper bound built specs until the memory ran out (1e8: 24 GB, killed).
        return check_int(_python_int(n), f"{self.name}: the number of tasks", 1, MAX_TASKS)

    def sample(self, n: int, seed: int, horizon: int = DEFAULT_HORIZON) -> list[TaskSpec]:
        """`n` task specs drawn with `np.random.default_rng(seed)`: the same seed, the same tasks."""
        n = self._count(n)
        seed = check_int(_python_int(seed), f"{self.name}: the sample seed", 0)
        rng = np.random.default_rng(seed)
        return [self.spec(i, {p.name: p.sample(rng) for p in self.params}, horizon) for i in range(n)]

    def reference_tasks(self, n: int | None = None, horizon: int = DEFAULT_HORIZON) -> list[TaskSpec]:
        """The family's explicit task list (first `n`)."""
        n = None if n is None else self._count(n)
        chosen = self.reference if n is None else self.reference[:n]
        if n is not None and n > len(self.reference):
            raise TaskSpecError(f"{self.name} has {len(self.reference)} reference tasks, asked for {n}")
        return [self.spec(i, p, horizon) for i, p in enumerate(chosen)]


def _velocity_reward(weight: float, ctrl: float, alive: float) -> RewardFn:
    def reward(action: np.ndarray, info: dict, env_reward: float, params: dict) -> float:
        speed_error = abs(float(info["x_velocity"]) - params["goal_velocity"])
        return -weight * speed_error - ctrl * float(np.sum(np.square(action))) + alive

    return reward


def _swimmer_dir_reward(action: np.ndarray, info: dict, env_reward: float, params: dict) -> float:
    d = params["goal_direction"]
    forward = float(info["x_velocity"]) * math.cos(d) + float(info["y_velocity"]) * math.sin(d)
    return forward - 1e-4 * float(np.sum(np.square(action)))


def _ant_dir_reward(action: np.ndarray, info: dict, env_reward: float, params: dict) -> float:
    d = params["goal_direction"]
    forward = float(info["x_velocity"]) * math.cos(d) + float(info["y_velocity"]) * math.sin(d)
    # Ant-v5's own terms: reward_ctrl = -0.5 ||a||^2, reward_contact, reward_survive = 1.
    return forward + float(info["reward_ctrl"]) + float(info["reward_contact"]) + float(info["reward_survive"])


def _env_reward(action: np.ndarray, info: dict, env_reward: float, params: dict) -> float:
    return float(env_reward)


def _register_pump_turbine() -> None:
    from cugro_ros.core.pump_turbine.env import register_envs

    register_envs()


# Walker2d-v5 model sizes: 8 bodies (incl. world), 9 dofs, 8 geoms.
_WALKER_SIZES = {"body_mass": 8, "body_inertia": 24, "dof_damping": 9, "geom_friction": 24}
_LOG_SCALE_LIMIT = 3.0
_TWO_PI = 2.0 * math.pi


def _walker_reference() -> tuple[dict[str, Any], ...]:
    rng = np.random.default_rng(2024)
    return tuple(
        {name: [float(x) for x in rng.uniform(-_LOG_SCALE_LIMIT, _LOG_SCALE_LIMIT, size)]
         for name, size in _WALKER_SIZES.items()}
        for _ in range(5)
    )


FAMILIES: dict[str, TaskFamily] = {
    f.name: f
    for f in (
        TaskFamily(
            "halfcheetah_vel", "HalfCheetah-v5", (ScalarParam("goal_velocity", 0.0, 2.0),),
            _velocity_reward(1.0, 0.05, 0.0),
            tuple({"goal_velocity": g} for g in (0.075, 0.45, 0.825, 1.2, 1.575)),
            doc="run forward at a goal velocity",
        ),
        TaskFamily(
            "hopper_vel", "Hopper-v5", (ScalarParam("goal_velocity", 0.0, 1.0),),
            _velocity_reward(4.0, 0.01, 1.0),
            tuple({"goal_velocity": g} for g in (0.1, 0.3, 0.5, 0.7, 0.9)),
            doc="hop forward at a goal velocity",
        ),
        TaskFamily(
            "walker_params", "Walker2d-v5",
            tuple(VectorParam(n, s, -_LOG_SCALE_LIMIT, _LOG_SCALE_LIMIT) for n, s in _WALKER_SIZES.items()),
            _env_reward, _walker_reference(),
            doc="walk forward with rescaled body parameters (1.5^u per element)",
        ),
        TaskFamily(
            "swimmer_dir", "Swimmer-v5", (ScalarParam("goal_direction", 0.0, _TWO_PI, high_open=True),),
            _swimmer_dir_reward,
            tuple({"goal_direction": g % _TWO_PI} for g in (1.2034, 3.6166, 5.4289, 6.7543, 8.2543)),
            doc="swim in a goal direction (radians)",
        ),
        TaskFamily(
            "ant_dir", "Ant-v5", (ScalarParam("goal_direction", 0.0, _TWO_PI, high_open=True),),
            _ant_dir_reward,
            tuple({"goal_direction": g} for g in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi, 0.25 * math.pi)),
            env_kwargs={"include_cfrc_ext_in_observation": False},
            doc="walk in a goal direction (radians)",
        ),
        TaskFamily(
            # seed 002's blow-out plant, continuous air supply (Eqs. 44-45, reward Eq. 48); the tasks are
            # guide-vane openings: the thesis's closed vanes (g_min) and its Table 20 openings
            "pump_turbine", "PumpTurbine-Continuous-v0", (ScalarParam("guide_vane", 0.001, 0.034),),
            _env_reward, tuple({"guide_vane": g} for g in (0.001, 0.006, 0.014, 0.034)),
            doc="blow the water out of a pump-turbine housing and hold it between h_crit and h_blow-out "
                "(guide-vane opening in m; 121 samples of 1 s)",
            params_to_env=True, register=_register_pump_turbine,
        ),
    )
}


def get_family(name: Any) -> TaskFamily:
    if not isinstance(name, str):
        raise TaskSpecError(f"task spec field 'family' must be a string, got {type(name).__name__}")
    try:
        return FAMILIES[name]
    except KeyError:
        raise TaskSpecError(f"unknown task family '{name}' in field 'family'; known: {sorted(FAMILIES)}") from None


def validate_spec(spec: TaskSpec) -> None:
    family = get_family(spec.family)
    if isinstance(spec.index, bool) or not isinstance(spec.index, int) or spec.index < 0:
        raise TaskSpecError(f"task spec field 'index' must be a non-negative integer, got {spec.index!r}")
    if isinstance(spec.horizon, bool) or not isinstance(spec.horizon, int) or spec.horizon < 1:
        raise TaskSpecError(f"task spec field 'horizon' must be a positive integer, got {spec.horizon!r}")
    if spec.env_id != family.env_id:
        raise TaskSpecError(f"task spec field 'env_id' is '{spec.env_id}', family {spec.family} uses '{family.env_id}'")
    if not isinstance(spec.params, dict):
        raise TaskSpecError(f"task spec field 'params' must be an object, got {type(spec.params).__name__}")
    expected = {p.name for p in family.params}
    missing, unknown = expected - set(spec.params), set(spec.params) - expected
    if missing:
        raise TaskSpecError(f"params is missing {sorted(missing)} for family {spec.family}")
    if unknown:
        raise TaskSpecError(f"params has unknown field(s) {sorted(unknown)} for family {spec.family}")
    for p in family.params:
        p.check(spec.params[p.name], "params")


def sample_tasks(family: str, n: int, seed: int, horizon: int = DEFAULT_HORIZON) -> list[TaskSpec]:
    return get_family(family).sample(n, seed, horizon)


def reference_tasks(family: str, n: int | None = None, horizon: int = DEFAULT_HORIZON) -> list[TaskSpec]:
    return get_family(family).reference_tasks(n, horizon)


# --------------------------------------------------------------------------------------------
# Environments


class TaskRewardWrapper(gym.Wrapper):
    """Replaces the env's reward with the family's task reward; keeps the env's own in info."""

    def __init__(self, env: gym.Env, spec: TaskSpec):
        super().__init__(env)
        self.task = spec
        self._reward = get_family(spec.family).reward

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, env_reward=env_reward)
        reward = self._reward(np.asarray(action, dtype=np.float64), info, float(env_reward), self.task.params)
        return obs, reward, terminated, truncated, info


def _apply_walker_params(env: gym.Env, params: dict[str, Any]) -> None:
    """Scale the model's parameters from their defaults by 1.5^u, element-wise."""
    model = env.unwrapped.model
    for name in _WALKER_SIZES:
        array = getattr(model, name)
        scale = np.power(1.5, np.asarray(params[name], dtype=np.float64)).reshape(array.shape)
        array[:] = array * scale


def make_env(spec: TaskSpec, **kwargs: Any) -> gym.Env:
    """A gymnasium env for `spec`: the family's reward and a time limit of `spec.horizon` steps.

    A fresh env is built for each call, so model parameter edits never leak between tasks.
    """
    validate_spec(spec)
    family = get_family(spec.family)
    if family.register is not None:
        family.register()
    params = dict(spec.params) if family.params_to_env else {}
    _prepare_mujoco(spec.env_id)
    env = gym.make(spec.env_id, max_episode_steps=spec.horizon, **{**family.env_kwargs, **params, **kwargs})
    if spec.family == "walker_params":
        _apply_walker_params(env, spec.params)
    return TaskRewardWrapper(env, spec)


def env_dims(spec: TaskSpec) -> tuple[int, int]:
    """(observation dim, action dim) of the task's env."""
    env = make_env(spec)
    try:
        return int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape))
    finally:
        env.close()
