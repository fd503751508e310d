"""Task families defined outside the package: a mapping in a task file or behind a package's entry point.

The form (only `name` is required; exactly one of `env_id`, `env_factory` or the robot keys)::

    family:
      name: my_pendulum
      env_id: Pendulum-v1           # a gymnasium id; 'module:Id' imports the module first (gymnasium's rule)
      env_factory: my_pkg.envs:make # instead of env_id: called with env_kwargs and the task's params
      env_kwargs: {}                # constructor keywords every task shares
      reward: my_pkg.rewards:speed  # reward(action, info, env_reward, params) -> float; default the env's
      params: {g: [1.0, 20.0]}      # declared parameters: checked against the range, sampled by sample_seed
      reference_tasks: [{g: 9.81}]  # the family's reference list (num_tasks without sample_seed)
      step_seconds: 0.05            # simulated seconds per step, for an env without `dt`
      observation_size: 12          # a robot with no env: the observation size and the action bounds
      action_low: [-1.0, -1.0]
      action_high: [1.0, 1.0]
      description: one line for `cugro tasks`

Without `params`, a task's params may be any constructor keywords (numbers, bools, strings, lists).
Every spec of the family carries this mapping, so a dataset or checkpoint can build its env again.

Code references ('module:attribute') are imported only when an env is built or a reward computed, never
to read a spec; a spec arrives in messages and files, so a reference may name neither the standard
library nor a private attribute, and must be a Python function (an env factory may also be a class).
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import dataclass
from typing import Any

from cugro_ros.core import code_reference
from cugro_ros.core.families.family import RobotSpaces, TaskFamily, env_reward
from cugro_ros.core.families.params import (
    ScalarParam,
    TaskSpecError,
    check_int,
    check_keyword_value,
    check_number,
)

DEFINITION_KEYS = ("name", "env_id", "env_factory", "env_kwargs", "reward", "params", "reference_tasks",
                   "step_seconds", "observation_size", "action_low", "action_high", "description",
                   "provided_by")
_ROBOT_KEYS = ("observation_size", "action_low", "action_high")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_\-]{0,63}\Z")
_REFERENCE = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*\Z")


@dataclass(frozen=True)
class CodeReference:
    """A 'module:attribute' of a family definition, imported on first use."""

    ref: str
    family: str
    key: str
    provided_by: str = ""

    def resolve(self) -> Any:
        return _resolve(self.ref, self.family, self.key, self.provided_by)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.resolve()(*args, **kwargs)


def check_importable_name(ref: str, where: str, key: str) -> str:
    return code_reference.check_importable_name(ref, where, key, TaskSpecError)


@functools.lru_cache(maxsize=256)
def _resolve(ref: str, family: str, key: str, provided_by: str) -> Any:
    hint = f" (the family comes from {provided_by}: install it)" if provided_by else ""
    return code_reference.import_reference(ref, f"family {family}: {key} '{ref}'", TaskSpecError,
                                           classes=key == "env_factory", missing_hint=hint)


def canonical_definition(data: Any, where: str) -> dict[str, Any]:
    """The definition checked for form (nothing imported), as the JSON-ready mapping a spec carries."""
    if not isinstance(data, dict):
        raise TaskSpecError(f"{where} must be a family name or a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - set(DEFINITION_KEYS))
    if unknown:
        raise TaskSpecError(f"{where} has unknown key(s) {unknown}; known: {list(DEFINITION_KEYS)}")
    name = data.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise TaskSpecError(f"{where}.name must be a name of letters, digits, '_' or '-' (starting with a "
                            f"letter), got {name!r}")
    where = f"{where} (family {name})"
    out: dict[str, Any] = {"name": name}
    sources = [k for k in ("env_id", "env_factory") if data.get(k) is not None]
    robot = [k for k in _ROBOT_KEYS if data.get(k) is not None]
    if len(sources) + bool(robot) != 1:
        raise TaskSpecError(f"{where} needs exactly one of env_id, env_factory, or a robot's "
                            f"{'/'.join(_ROBOT_KEYS)}; got {sources + robot or 'none'}")
    for key in ("env_id", "description", "provided_by"):
        if data.get(key) is not None:
            if not isinstance(data[key], str) or not data[key].strip():
                raise TaskSpecError(f"{where}.{key} must be a non-empty string, got {data[key]!r}")
            out[key] = data[key]
    if "env_id" in out and ":" in out["env_id"]:
        check_importable_name(out["env_id"], where, "env_id")
    for key in ("env_factory", "reward"):
        if data.get(key) is not None:
            ref = data[key]
            if not isinstance(ref, str) or not _REFERENCE.match(ref):
                raise TaskSpecError(f"{where}.{key} must be 'module:function', got {ref!r}")
            out[key] = check_importable_name(ref, where, key)
    if robot:
        out.update(_robot_keys(data, where))
        for key in ("env_kwargs", "reward", "step_seconds"):
            if data.get(key) is not None:
                raise TaskSpecError(f"{where}.{key} means nothing for a robot family (it has no env)")
    if data.get("env_kwargs") is not None:
        kwargs = data["env_kwargs"]
        if not isinstance(kwargs, dict):
            raise TaskSpecError(f"{where}.env_kwargs must be a mapping, got {type(kwargs).__name__}")
        for k, v in kwargs.items():
            if not isinstance(k, str) or not k.isidentifier():
                raise TaskSpecError(f"{where}.env_kwargs key {k!r} is not a keyword argument name")
            check_keyword_value(v, f"{where}.env_kwargs.{k}")
        out["env_kwargs"] = {k: kwargs[k] for k in sorted(kwargs)}
    if data.get("step_seconds") is not None:
        seconds = check_number(data["step_seconds"], f"{where}.step_seconds")
        if seconds <= 0:
            raise TaskSpecError(f"{where}.step_seconds must be > 0, got {seconds}")
        out["step_seconds"] = seconds
    if data.get("params") is not None:
        out["params"] = _param_ranges(data["params"], where)
    if data.get("reference_tasks") is not None:
        tasks = data["reference_tasks"]
        if not isinstance(tasks, list) or not tasks or not all(isinstance(t, dict) for t in tasks):
            raise TaskSpecError(f"{where}.reference_tasks must be a non-empty list of params mappings")
        out["reference_tasks"] = [{k: t[k] for k in sorted(t)} for t in tasks]
    return out


def _robot_keys(data: dict[str, Any], where: str) -> dict[str, Any]:
    missing = [k for k in _ROBOT_KEYS if data.get(k) is None]
    if missing:
        raise TaskSpecError(f"{where}: a robot family needs {list(_ROBOT_KEYS)}; missing {missing}")
    size = check_int(data["observation_size"], f"{where}.observation_size", 1, 100_000)
    bounds = {}
    for key in ("action_low", "action_high"):
        value = data[key]
        if not isinstance(value, list) or not value:
            raise TaskSpecError(f"{where}.{key} must be a non-empty list of numbers")
        bounds[key] = [check_number(v, f"{where}.{key}[{i}]") for i, v in enumerate(value)]
    low, high = bounds["action_low"], bounds["action_high"]
    if len(low) != len(high) or any(lo >= hi for lo, hi in zip(low, high, strict=True)):
        raise TaskSpecError(f"{where}: action_low and action_high must have the same length and low < high "
                            "in every entry")
    return {"observation_size": size, **bounds}


def _param_ranges(params: Any, where: str) -> dict[str, list[float]]:
    if not isinstance(params, dict) or not params:
        raise TaskSpecError(f"{where}.params must map parameter names to [low, high]")
    out = {}
    for name in sorted(params):
        value = params[name]
        if not isinstance(name, str) or not name.isidentifier():
            raise TaskSpecError(f"{where}.params key {name!r} is not a keyword argument name")
        if not isinstance(value, list) or len(value) != 2:
            raise TaskSpecError(f"{where}.params.{name} must be [low, high], got {value!r}")
        low, high = (check_number(v, f"{where}.params.{name}") for v in value)
        if not low < high:
            raise TaskSpecError(f"{where}.params.{name}: low {low} must be below high {high}")
        out[name] = [low, high]
    return out


def family_from_definition(data: Any, where: str = "family") -> TaskFamily:
    """The family a definition describes; builds nothing and imports nothing."""
    canonical = canonical_definition(data, where)
    return _build(json.dumps(canonical, sort_keys=True))


@functools.lru_cache(maxsize=256)
def _build(text: str) -> TaskFamily:
    d = json.loads(text)
    name, provided_by = d["name"], d.get("provided_by", "")
    params = tuple(ScalarParam(k, lo, hi) for k, (lo, hi) in d.get("params", {}).items())
    robot = (RobotSpaces(d["observation_size"], tuple(d["action_low"]), tuple(d["action_high"]))
             if "observation_size" in d else None)
    family = TaskFamily(
        name=name, env_id=d.get("env_id", ""), params=params,
        reward=CodeReference(d["reward"], name, "reward", provided_by) if "reward" in d else env_reward,
        reference=tuple(d.get("reference_tasks", ())), env_kwargs=d.get("env_kwargs", {}),
        doc=d.get("description", ""), params_to_env=True,
        env_factory=CodeReference(d["env_factory"], name, "env_factory", provided_by) if "env_factory" in d else None,
        robot=robot, step_seconds=d.get("step_seconds"), open_params=not params, definition=d,
        source=provided_by or "definition",
    )
    for i, task in enumerate(family.reference):
        family.check_params(task, f"family {name}: reference_tasks[{i}]")
    return family
