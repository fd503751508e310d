"""Task families from outside the package, read from a definition: checked for form without importing
anything, recorded in every spec, built into real gymnasium envs, and refused with the key named."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cugro_ros.core.families.definition import DEFINITION_KEYS
from cugro_ros.core.simulation import TaskSimulator
from cugro_ros.core.task_sequence import parse_task_sequence
from cugro_ros.core.tasks import (
    TaskSpec,
    TaskSpecError,
    action_bounds,
    env_dims,
    make_env,
    reference_tasks,
    sample_tasks,
)

PENDULUM = {"name": "my_pendulum", "env_id": "Pendulum-v1"}


def _file(family, tasks=({"params": {"g": 9.81}}, {"params": {"g": 5.0}}), **top):
    return parse_task_sequence({"family": family, "horizon": 100, "tasks": list(tasks), **top}, "tasks.yaml")


def test_a_task_file_family_builds_its_gymnasium_env_with_each_tasks_keywords():
    specs = _file(PENDULUM)
    assert [s.family for s in specs] == ["my_pendulum"] * 2
    assert [s.definition for s in specs] == [PENDULUM] * 2
    envs = [make_env(s) for s in specs]
    assert [e.unwrapped.g for e in envs] == [9.81, 5.0]         # the task's params reached the constructor
    assert envs[1].spec.max_episode_steps == 100
    assert env_dims(specs[0]) == (3, 1) and action_bounds(specs[0]) == ([-2.0], [2.0])
    assert TaskSimulator(specs[0]).dt == pytest.approx(0.05)


def test_a_spec_carries_its_definition_through_json_exactly():
    spec = _file({**PENDULUM, "env_kwargs": {"render_mode": "rgb_array"}, "description": "mine"})[1]
    again = TaskSpec.from_json(spec.to_json())
    assert again == spec and again.to_json() == spec.to_json()
    assert '"definition":' in spec.to_json()
    # a built-in family's JSON is what it always was (no definition field)
    assert "definition" not in reference_tasks("hopper_vel", 1)[0].to_json()


def test_the_env_reward_is_the_envs_own_unless_a_reward_is_named():
    env = make_env(_file(PENDULUM)[0])
    env.reset(seed=0)
    _, reward, *_, info = env.step(np.array([0.5]))
    assert reward == info["env_reward"]


def test_declared_ranges_check_and_sample_the_params():
    family = {**PENDULUM, "params": {"g": [2.0, 12.0]}}
    specs = sample_tasks(family, 4, seed=3)
    assert specs == sample_tasks(family, 4, seed=3)
    assert all(2.0 <= s.params["g"] <= 12.0 for s in specs)
    with pytest.raises(TaskSpecError, match=r"params.g=20.0 is out of range \[2.0, 12.0\]"):
        _file(family, [{"params": {"g": 20.0}}])
    with pytest.raises(TaskSpecError, match=r"is missing \['g'\]"):
        _file(family, [{"params": {}}])
    with pytest.raises(TaskSpecError, match="declares no parameter ranges"):
        sample_tasks(PENDULUM, 2, seed=0)


def test_reference_tasks_and_num_tasks():
    family = {**PENDULUM, "reference_tasks": [{"g": 9.81}, {"g": 3.0}, {"g": 7.0}]}
    specs = parse_task_sequence({"family": family, "num_tasks": 2}, "tasks.yaml")
    assert [s.params for s in specs] == [{"g": 9.81}, {"g": 3.0}]
    with pytest.raises(TaskSpecError, match="no reference tasks"):
        parse_task_sequence({"family": PENDULUM, "num_tasks": 2}, "tasks.yaml")


@pytest.mark.parametrize(("family", "match"), [
    ({**PENDULUM, "env_idd": "x"}, r"unknown key\(s\) \['env_idd'\]"),
    ({"env_id": "Pendulum-v1"}, r"name must be a name"),
    ({"name": "p"}, r"exactly one of env_id, env_factory, or a robot's"),
    ({**PENDULUM, "env_factory": "my_pkg:make"}, r"exactly one of env_id, env_factory"),
    ({**PENDULUM, "reward": "os:system"}, r"reward 'os:system' names the standard library"),
    ({**PENDULUM, "reward": "builtins:eval"}, r"names the standard library"),
    ({**PENDULUM, "reward": "my_pkg:_private"}, r"names a private module or attribute"),
    ({**PENDULUM, "reward": "not a reference"}, r"reward must be 'module:function'"),
    ({**PENDULUM, "env_id": "subprocess:Foo-v0"}, r"env_id 'subprocess:Foo-v0' names the standard library"),
    ({**PENDULUM, "params": {"g": [3.0, 1.0]}}, r"low 3.0 must be below high 1.0"),
    ({**PENDULUM, "step_seconds": 0}, r"step_seconds must be > 0"),
    ({"name": "halfcheetah_vel", "env_id": "Pendulum-v1"}, r"'halfcheetah_vel' is already a family \(built-in\)"),
    ({"name": "arm", "observation_size": 4, "action_low": [-1], "action_high": [1], "reward": "m:r"},
     r"reward means nothing for a robot family"),
    ({"name": "arm", "observation_size": 4, "action_low": [-1, 0], "action_high": [1]},
     r"same length and low < high"),
])
def test_a_bad_definition_is_refused_naming_the_key(family, match):
    with pytest.raises(TaskSpecError, match=match) as caught:
        _file(family)
    assert "tasks.yaml" in str(caught.value)


def test_every_key_of_the_form_is_documented_in_the_module():
    from cugro_ros.core.families import definition

    for key in DEFINITION_KEYS:
        if key != "provided_by":        # written by the registry, not by users
            assert f"      {key}:" in definition.__doc__, key


@pytest.mark.parametrize(("params", "match"), [
    ({"g": float("nan")}, r"params.g must be finite"),
    ({"g": {"a": 1}}, r"params.g must be a number, bool, string or list"),
    ({"g": [[1.0]]}, r"not a nested list"),
    ({"not-a-name": 1.0}, r"is not a keyword argument name"),
])
def test_task_params_must_be_json_constructor_keywords(params, match):
    with pytest.raises(TaskSpecError, match=match):
        _file(PENDULUM, [{"params": params}])


def test_a_task_param_that_env_kwargs_also_sets_is_refused():
    with pytest.raises(TaskSpecError, match=r"params.g is also in family my_pendulum's env_kwargs"):
        _file({**PENDULUM, "env_kwargs": {"g": 3.0}})


def test_a_definition_in_a_spec_must_carry_the_specs_name():
    spec = _file(PENDULUM)[0].to_dict()
    with pytest.raises(TaskSpecError, match="its definition's name 'other'"):
        TaskSpec.from_dict({**spec, "definition": {**PENDULUM, "name": "other"}})
    with pytest.raises(TaskSpecError, match="built-in family 'hopper_vel' carries a definition"):
        TaskSpec.from_dict({**reference_tasks("hopper_vel", 1)[0].to_dict(), "definition": PENDULUM})


def test_nothing_is_imported_to_read_a_spec_and_a_missing_module_is_named_when_the_env_is_built():
    spec = _file({**PENDULUM, "reward": "no_such_pkg.rewards:speed"})[0]
    again = TaskSpec.from_json(spec.to_json())            # reading needs no import
    with pytest.raises(TaskSpecError, match=r"reward 'no_such_pkg.rewards:speed' cannot be imported: no "
                                            r"module named 'no_such_pkg'"):
        make_env(again)


def test_an_unregistered_env_id_or_a_bad_keyword_is_named():
    with pytest.raises(TaskSpecError, match=r"env_id 'NoSuchEnv-v3' cannot be made"):
        make_env(_file({"name": "x", "env_id": "NoSuchEnv-v3"}, [{"params": {}}])[0])
    with pytest.raises(TaskSpecError, match=r"refused the keyword arguments \['gg'\]"):
        make_env(_file(PENDULUM, [{"params": {"gg": 1.0}}])[0])


def test_an_env_with_discrete_actions_is_refused():
    with pytest.raises(TaskSpecError, match=r"action space is Discrete\(2\).*continuous"):
        make_env(_file({"name": "cart", "env_id": "CartPole-v1"}, [{"params": {}}])[0])


def test_a_robot_family_has_spaces_but_no_env():
    robot = {"name": "arm", "observation_size": 4, "action_low": [-1.0, -2.0], "action_high": [1.0, 2.0]}
    spec = _file(robot, [{"params": {}}])[0]
    assert env_dims(spec) == (4, 2) and action_bounds(spec) == ([-1.0, -2.0], [1.0, 2.0])
    with pytest.raises(TaskSpecError, match="describes a robot: it has no env"):
        make_env(spec)


def test_a_task_reward_named_by_reference_is_used(tmp_path, monkeypatch):
    (tmp_path / "my_rewards.py").write_text(
        "def effort(action, info, env_reward, params):\n    return env_reward - float((action ** 2).sum())\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    env = make_env(_file({**PENDULUM, "reward": "my_rewards:effort"})[0])
    env.reset(seed=0)
    _, reward, *_, info = env.step(np.array([1.5]))
    assert math.isclose(reward, info["env_reward"] - 2.25)


def test_an_env_factory_builds_the_env_and_the_horizon_still_holds(tmp_path, monkeypatch):
    (tmp_path / "my_envs.py").write_text(
        "from gymnasium.envs.classic_control.pendulum import PendulumEnv\n"
        "def heavy(g=10.0, mass=1.0):\n    env = PendulumEnv(g=g)\n    env.m = mass\n    return env\n"
        "NOT_A_FUNCTION = 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = _file({"name": "heavy", "env_factory": "my_envs:heavy", "params": {"g": [1.0, 20.0], "mass": [0.1, 5.0]}},
                 [{"params": {"g": 4.0, "mass": 2.5}}])[0]
    env = make_env(spec)
    assert (env.unwrapped.g, env.unwrapped.m) == (4.0, 2.5)
    env.reset(seed=0)
    steps = 0
    while not any(env.step(np.array([0.0]))[2:4]):
        steps += 1
    assert steps + 1 == 100
    bad = _file({"name": "heavy", "env_factory": "my_envs:NOT_A_FUNCTION"}, [{"params": {}}])[0]
    with pytest.raises(TaskSpecError, match=r"env_factory 'my_envs:NOT_A_FUNCTION' must be a function or a class"):
        make_env(bad)
