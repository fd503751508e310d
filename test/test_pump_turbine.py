"""The pump-turbine blow-out plant (seed 002): spaces and reward as the thesis writes them, the
calibration against its Table 6, the controllers, the task family, and bad input refused."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.pump_turbine import ENV_IDS, PlantError, PlantParams, PumpTurbineEnv
from cugro_ros.core.pump_turbine.calibration import TARGETS, calibrate
from cugro_ros.core.pump_turbine.controllers import PID, Hysteresis, episode_returns
from cugro_ros.core.pump_turbine.plant import reward


def test_the_calibrated_plant_gives_table_6_within_one_percent():
    result = calibrate(PlantParams())
    for key, target in TARGETS.items():
        assert abs(result["returns"][key] - target) <= 0.01 * abs(target), (key, result["returns"])
    assert result["returns"]["hysteresis_return"] > result["returns"]["pid_return"]   # as in the thesis


@pytest.mark.parametrize("variant,obs_high,action", [
    ("discrete", [0.807, 100.0], None),
    ("continuous", [0.807, 0.807], [100.0]),
    ("extended", [0.807, 0.807, 0.034], [100.0, 0.034]),
])
def test_spaces_are_eqs_42_to_47(variant, obs_high, action):
    env = gym.make(ENV_IDS[variant])
    np.testing.assert_allclose(env.observation_space.high, obs_high, rtol=1e-6)
    if action is None:
        assert env.action_space.n == 2
    else:
        np.testing.assert_allclose(env.action_space.high, action, rtol=1e-6)
        assert np.all(env.action_space.low == 0)
    obs, _ = env.reset(seed=0)
    assert obs[0] == pytest.approx(0.767) and obs.shape == env.observation_space.shape


def test_reward_is_eq_48_with_the_air_as_a_fraction():
    p = PlantParams()
    h = np.array([0.7, 0.639, 0.5, 0.2, 0.1])
    np.testing.assert_allclose(reward(p, h, np.zeros(5), np.zeros(5)), [-0.7, -0.639, 1.0, 1.0, -1.0])
    assert reward(p, np.array([0.5]), np.array([0.3]), np.array([1.0]))[0] == pytest.approx(1.0 - 0.7 - 0.3)


def test_an_episode_is_121_samples_and_the_env_matches_the_vectorised_search():
    env = PumpTurbineEnv("discrete")
    controller = Hysteresis(on=0.455, off=0.24)
    obs, _ = env.reset()
    total, steps, truncated = 0.0, 0, False
    while not truncated:
        obs, r, terminated, truncated, _ = env.step(controller.act(obs))
        assert not terminated
        total, steps = total + r, steps + 1
    assert steps == 121
    assert total == pytest.approx(float(episode_returns(env.params, controller)[0]), abs=1e-9)
    env = PumpTurbineEnv("continuous")
    pid, state = PID(0.33, 996.0, 0.0, 0.02), {}
    obs, _ = env.reset()
    total = 0.0
    for _ in range(121):
        obs, r, _, truncated, _ = env.step(pid.act(obs, state))
        total += r
    assert truncated
    assert total == pytest.approx(float(episode_returns(env.params, pid)[0]), abs=1e-3)


def test_bad_actions_and_parameters_are_refused_with_their_reason():
    env = PumpTurbineEnv("continuous")
    env.reset()
    for bad in ([np.nan], [1.0, 2.0], [np.inf]):
        with pytest.raises(ValueError, match="finite number"):
            env.step(bad)
    disc = PumpTurbineEnv("discrete")
    disc.reset()
    with pytest.raises(ValueError, match="0 or 1"):
        disc.step(2)
    with pytest.raises(PlantError, match="guide_vane=0.5: the opening must be in"):
        PumpTurbineEnv(guide_vane=0.5)
    with pytest.raises(PlantError, match="h_init=-0.1"):
        PlantParams(h_init=-0.1)
    with pytest.raises(PlantError, match="pressure_bar=0.5: compressed air must be above atmospheric"):
        PlantParams(pressure_bar=0.5)
    with pytest.raises(PlantError, match="must be a finite number"):
        PlantParams(r_air=float("nan"))


def test_the_family_runs_in_the_simulator_and_refuses_what_the_mujoco_families_refuse():
    from cugro_ros.core.simulation import ActionError, TaskSimulator
    from cugro_ros.core.tasks import reference_tasks

    specs = reference_tasks("pump_turbine")
    assert [s.params["guide_vane"] for s in specs] == [0.001, 0.006, 0.014, 0.034]
    sim = TaskSimulator(specs[2], seed=0)
    assert (sim.layout.obs_dim, sim.layout.act_dim) == (2, 1)
    t = sim.step(np.array([50.0]))
    assert np.isfinite(t.reward)
    for bad in (np.array([np.nan]), np.array([1.0, 2.0]), np.array([150.0])):
        with pytest.raises(ActionError):
            sim.check_action(bad)
    # a wider opening leaks more: holding the level costs more air, the best returns drop
    wide = calibrate(PlantParams(guide_vane=0.034))["returns"]
    assert wide["hysteresis_return"] < TARGETS["hysteresis_return"]


def test_the_command_prints_the_three_returns_as_its_last_line(capsys):
    assert cugro_main(["pump-turbine", "calibrate"]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(last) == set(TARGETS)
    assert all(abs(last[k] - TARGETS[k]) <= 0.01 * abs(TARGETS[k]) for k in TARGETS)
    assert cugro_main(["pump-turbine", "calibrate", "--set", "guide_vane=0.5"]) == 2
    assert "guide_vane=0.5" in capsys.readouterr().err
    assert cugro_main(["tasks", "pump_turbine"]) == 0
    assert "PumpTurbine-Continuous-v0" in capsys.readouterr().out


def test_the_pid_controller_collects_a_dataset_and_is_refused_elsewhere(tmp_path, capsys):
    from cugro_ros.core.data import read_dataset

    out = tmp_path / "pid"
    assert cugro_main(["collect", "--family", "pump_turbine", "--tasks", "1", "--profile", "test", "--agent", "pid",
                       "--steps", "363", "--warmup-steps", "0", "--out", str(out)]) == 0
    ds = read_dataset(sorted(out.glob("*.mcap")))
    assert len(ds) == 363 and ds.metadata.get("agent", "pid") == "pid"
    # deterministic acting is the calibrated PID itself: its return at g_min is the calibration's
    assert ds.behavior_return == pytest.approx(calibrate(PlantParams())["returns"]["pid_return"], abs=1.0)
    assert np.all((ds.actions >= 0) & (ds.actions <= 100))
    capsys.readouterr()
    assert cugro_main(["collect", "--family", "halfcheetah_vel", "--tasks", "1", "--profile", "test", "--agent", "pid",
                       "--out", str(tmp_path / "no")]) == 2
    assert "agent 'pid' controls the pump_turbine family only" in capsys.readouterr().err


def test_the_hysteresis_controller_acts_on_the_continuous_observation_as_on_the_discrete_one():
    from cugro_ros.core.agents import make_agent, resolve_agent

    agent = make_agent(resolve_agent("hysteresis", "pump_turbine"), 2, 1, [0.0], [100.0])
    env = PumpTurbineEnv("continuous")
    obs, _ = env.reset()
    total = 0.0
    for _ in range(121):
        obs, r, _, _, _ = env.step(agent.act(obs, deterministic=True))
        total += r
    assert total == pytest.approx(calibrate(PlantParams())["returns"]["hysteresis_return"], abs=1e-9)
    with pytest.raises(ValueError, match="pump_turbine family only"):
        resolve_agent("hysteresis", "swimmer_dir")
