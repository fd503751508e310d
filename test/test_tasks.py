import math

import numpy as np
import pytest

from cugro_ros.core.tasks import (
    TaskSpec,
    TaskSpecError,
    builtin_families,
    env_dims,
    make_env,
    reference_tasks,
    sample_tasks,
)


@pytest.mark.parametrize("family", sorted(builtin_families()))
def test_spec_json_round_trip_is_exact(family):
    for spec in sample_tasks(family, 3, seed=7) + reference_tasks(family):
        again = TaskSpec.from_json(spec.to_json())
        assert again == spec
        assert again.to_json() == spec.to_json()


@pytest.mark.parametrize("family", sorted(builtin_families()))
def test_sampler_is_seeded(family):
    assert sample_tasks(family, 4, seed=3) == sample_tasks(family, 4, seed=3)
    assert sample_tasks(family, 4, seed=3) != sample_tasks(family, 4, seed=4)


def test_sampled_parameters_are_in_range():
    goals = [s.params["goal_velocity"] for s in sample_tasks("halfcheetah_vel", 200, seed=0)]
    assert 0.0 <= min(goals) and max(goals) <= 2.0
    goals = [s.params["goal_velocity"] for s in sample_tasks("hopper_vel", 200, seed=0)]
    assert max(goals) <= 1.0
    dirs = [s.params["goal_direction"] for s in sample_tasks("swimmer_dir", 200, seed=0)]
    assert 0.0 <= min(dirs) and max(dirs) < 2 * math.pi
    walker = sample_tasks("walker_params", 5, seed=0)
    assert all(-3 <= u <= 3 for s in walker for v in s.params.values() for u in v)


def test_reference_lists():
    goals = [s.params["goal_velocity"] for s in reference_tasks("halfcheetah_vel")]
    assert goals == [0.075, 0.45, 0.825, 1.2, 1.575]
    assert [s.index for s in reference_tasks("swimmer_dir", 3)] == [0, 1, 2]
    with pytest.raises(TaskSpecError, match="reference tasks"):
        reference_tasks("hopper_vel", 99)


@pytest.mark.parametrize("n", [0, -1, 2.0, True, 10_001, 10**8])
def test_a_task_count_out_of_range_is_refused_not_sliced_or_built(n):
    # reference[:-1] would quietly be every task but the last, [:0] none; 1e8 sampled specs filled 24 GB
    with pytest.raises(TaskSpecError, match=r"number of tasks must be an integer in \[1, 10000\]"):
        reference_tasks("halfcheetah_vel", n)
    with pytest.raises(TaskSpecError, match=r"number of tasks must be an integer in \[1, 10000\]"):
        sample_tasks("halfcheetah_vel", n, seed=3)
    assert len(reference_tasks("halfcheetah_vel", np.int64(2))) == 2


@pytest.mark.parametrize("argv", [["tasks", "nosuch"], ["tasks", "halfcheetah_vel", "-n", "-1"],
                                  ["tasks", "halfcheetah_vel", "--horizon", "0"],
                                  ["collect", "--family", "pump_turbine", "--tasks", "0", "--out", "unused"]])
def test_cli_refuses_a_bad_family_or_count_with_a_message(argv, capsys, tmp_path, monkeypatch):
    from cugro_ros.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith(f"cugro {argv[0]}: ") and "Traceback" not in captured.err
    assert not (tmp_path / "unused").exists()


@pytest.mark.parametrize(
    "data, field",
    [
        ({"family": "cartpole_vel", "index": 0, "params": {}}, "family"),
        ({"family": "halfcheetah_vel", "index": 0, "params": {"goal_velocity": 2.5}}, "goal_velocity"),
        ({"family": "halfcheetah_vel", "index": 0, "params": {"goal_velocity": "fast"}}, "goal_velocity"),
        ({"family": "halfcheetah_vel", "index": 0, "params": {"goal_velocity": float("nan")}}, "goal_velocity"),
        ({"family": "halfcheetah_vel", "index": 0, "params": {}}, "goal_velocity"),
        ({"family": "halfcheetah_vel", "index": 0, "params": {"goal_velocity": 1, "x": 1}}, "x"),
        ({"family": "halfcheetah_vel", "index": -1, "params": {"goal_velocity": 1}}, "index"),
        ({"family": "halfcheetah_vel", "index": 0, "horizon": 0, "params": {"goal_velocity": 1}}, "horizon"),
        ({"family": "halfcheetah_vel", "index": 0, "env_id": "Hopper-v5", "params": {"goal_velocity": 1}}, "env_id"),
        ({"family": "swimmer_dir", "index": 0, "params": {"goal_direction": 7.0}}, "goal_direction"),
        ({"family": "walker_params", "index": 0, "params": {"body_mass": [0.0]}}, "body_inertia"),
        ({"family": "halfcheetah_vel", "params": {"goal_velocity": 1}}, "index"),
        ({"family": "halfcheetah_vel", "index": 0, "colour": 1}, "colour"),
    ],
)
def test_invalid_specs_name_the_field(data, field):
    with pytest.raises(TaskSpecError, match=field):
        TaskSpec.from_dict(data)


def test_walker_param_vector_length_is_checked():
    spec = reference_tasks("walker_params", 1)[0]
    bad = dict(spec.params, dof_damping=[0.0] * 3)
    with pytest.raises(TaskSpecError, match="dof_damping must have 9 entries"):
        TaskSpec("walker_params", 0, bad)


def test_not_json():
    with pytest.raises(TaskSpecError, match="not valid JSON"):
        TaskSpec.from_json("{nope")


def _rollout(spec, steps=5, seed=0):
    env = make_env(spec)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        a = rng.uniform(-1, 1, size=env.action_space.shape)
        _, r, term, trunc, info = env.step(a)
        out.append((a, r, info))
        if term or trunc:
            break
    env.close()
    return out


def test_halfcheetah_vel_reward_by_hand():
    spec = reference_tasks("halfcheetah_vel")[2]
    for a, r, info in _rollout(spec):
        assert r == pytest.approx(-abs(info["x_velocity"] - 0.825) - 0.05 * np.sum(a * a), abs=1e-12)


def test_hopper_vel_reward_by_hand():
    spec = reference_tasks("hopper_vel")[1]
    for a, r, info in _rollout(spec):
        assert r == pytest.approx(-4 * abs(info["x_velocity"] - 0.3) - 0.01 * np.sum(a * a) + 1.0, abs=1e-12)


def test_swimmer_dir_reward_by_hand():
    spec = reference_tasks("swimmer_dir")[0]
    d = spec.params["goal_direction"]
    for a, r, info in _rollout(spec):
        expected = info["x_velocity"] * math.cos(d) + info["y_velocity"] * math.sin(d) - 1e-4 * np.sum(a * a)
        assert r == pytest.approx(expected, abs=1e-12)


def test_ant_dir_reward_by_hand():
    spec = reference_tasks("ant_dir")[1]  # pi/2: the y direction
    for a, r, info in _rollout(spec):
        expected = (info["y_velocity"] + info["x_velocity"] * math.cos(math.pi / 2) - 0.5 * np.sum(a * a)
                    + info["reward_contact"] + 1.0)
        assert r == pytest.approx(expected, abs=1e-9)


def test_walker_params_reward_and_model_scaling():
    spec = reference_tasks("walker_params")[0]
    default = make_env(TaskSpec("walker_params", 0, {k: [0.0] * len(v) for k, v in spec.params.items()}))
    env = make_env(spec)
    m0, m1 = default.unwrapped.model, env.unwrapped.model
    np.testing.assert_allclose(m1.body_mass, m0.body_mass * 1.5 ** np.asarray(spec.params["body_mass"]))
    np.testing.assert_allclose(m1.dof_damping, m0.dof_damping * 1.5 ** np.asarray(spec.params["dof_damping"]))
    env.reset(seed=0)
    np.testing.assert_allclose(m1.body_mass, m0.body_mass * 1.5 ** np.asarray(spec.params["body_mass"]))
    for a, r, info in _rollout(spec):
        # Walker2d-v5: forward velocity + healthy reward - 1e-3 ||a||^2
        assert r == pytest.approx(info["x_velocity"] + info["reward_survive"] - 1e-3 * np.sum(a * a), abs=1e-12)


def test_horizon_truncates():
    spec = TaskSpec("halfcheetah_vel", 0, {"goal_velocity": 1.0}, horizon=7)
    env = make_env(spec)
    env.reset(seed=0)
    flags = [env.step(env.action_space.sample())[3] for _ in range(7)]
    assert flags == [False] * 6 + [True]


def test_env_dims():
    assert env_dims(reference_tasks("halfcheetah_vel", 1)[0]) == (17, 6)
    assert env_dims(reference_tasks("ant_dir", 1)[0]) == (27, 8)
