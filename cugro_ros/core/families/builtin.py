"""The shared built-in task families: five on gymnasium's MuJoCo v5 envs (the projects add theirs,
core/projects.py: seed 002's pump-turbine plant, core/pump_turbine/family.py).

Each family documents its parameter, its reward and its reference task list (the CuGRO reference
code's goals where the paper names them).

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

import math
from typing import Any

import gymnasium as gym
import numpy as np

from cugro_ros.core.families.family import RewardFn, TaskFamily, env_reward
from cugro_ros.core.families.params import ScalarParam, VectorParam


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


# Walker2d-v5 model sizes: 8 bodies (incl. world), 9 dofs, 8 geoms.
WALKER_SIZES = {"body_mass": 8, "body_inertia": 24, "dof_damping": 9, "geom_friction": 24}
_LOG_SCALE_LIMIT = 3.0
_TWO_PI = 2.0 * math.pi


def _walker_reference() -> tuple[dict[str, Any], ...]:
    rng = np.random.default_rng(2024)
    return tuple(
        {name: [float(x) for x in rng.uniform(-_LOG_SCALE_LIMIT, _LOG_SCALE_LIMIT, size)]
         for name, size in WALKER_SIZES.items()}
        for _ in range(5)
    )


def apply_walker_params(env: gym.Env, params: dict[str, Any]) -> None:
    """Scale the model's parameters from their defaults by 1.5^u, element-wise."""
    model = env.unwrapped.model
    for name in WALKER_SIZES:
        array = getattr(model, name)
        scale = np.power(1.5, np.asarray(params[name], dtype=np.float64)).reshape(array.shape)
        array[:] = array * scale


MUJOCO_FAMILIES: dict[str, TaskFamily] = {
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
            tuple(VectorParam(n, s, -_LOG_SCALE_LIMIT, _LOG_SCALE_LIMIT) for n, s in WALKER_SIZES.items()),
            env_reward, _walker_reference(), configure_env=apply_walker_params,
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
    )
}
