"""The blow-out plant as a gymnasium env, in the thesis's three set-ups (Eqs. 42-47):

    variant      observation                           action
    discrete     (h_t [m], a_{t-1} [%])                 Discrete(2): 0 -> 0 % air, 1 -> 100 % air
    continuous   (h_t [m], h_{t-1} [m])                 Box([0], [100]): air supply in %
    extended     (h_t, h_{t-1} [m], g_{t-1} [m])        Box([0, 0], [100, g_max]): air in %, guide vane in m

Reward: Eq. 48 (plant.reward), with the air as a fraction (% / 100): that is the scale on which
Table 6's returns come out (no air at all: -97.58 over the 121 samples t = 0 .. 120 s). Step t
rewards the height h_t and the action a_t taken at it, then the plant runs one sample time; the
episode is truncated after the sample at t = 120 s (the thesis ends it there, it has no other
termination). At t = 0 the previous height is the initial one and the previous action is 0.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cugro_ros.core.pump_turbine.plant import PlantParams, advance, reward

VARIANTS = ("discrete", "continuous", "extended")


class PumpTurbineEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, variant: str = "continuous", guide_vane: float | None = None, h_init: float | None = None,
                 sample_time: float = 1.0, params: PlantParams | None = None):
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {list(VARIANTS)}, got {variant!r}")
        base = params or PlantParams()
        changes = {"sample_time": float(sample_time)}
        if guide_vane is not None:
            changes["guide_vane"] = float(guide_vane)
        if h_init is not None:
            changes["h_init"] = float(h_init)
        self.params = base.replace(**changes)       # PlantError names a parameter out of its range
        self.variant = variant
        p = self.params
        if variant == "discrete":
            self.observation_space = spaces.Box(np.zeros(2, np.float32), np.array([p.h_max, 100.0], np.float32))
            self.action_space = spaces.Discrete(2)
        elif variant == "continuous":
            self.observation_space = spaces.Box(np.zeros(2, np.float32), np.full(2, p.h_max, np.float32))
            self.action_space = spaces.Box(np.zeros(1, np.float32), np.full(1, 100.0, np.float32))
        else:
            self.observation_space = spaces.Box(np.zeros(3, np.float32),
                                                np.array([p.h_max, p.h_max, p.g_max], np.float32))
            self.action_space = spaces.Box(np.zeros(2, np.float32), np.array([100.0, p.g_max], np.float32))
        self._h = self._h_prev = p.h_init
        self._a_prev, self._g = 0.0, p.guide_vane
        self._t = 0

    @property
    def dt(self) -> float:
        """Simulated seconds per step (as MuJoCo envs report it; the simulator node paces by it)."""
        return self.params.sample_time

    def _obs(self) -> np.ndarray:
        if self.variant == "discrete":
            return np.array([self._h, 100.0 * self._a_prev], np.float32)
        if self.variant == "continuous":
            return np.array([self._h, self._h_prev], np.float32)
        return np.array([self._h, self._h_prev, self._g], np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)   # the plant is deterministic: the seed changes nothing
        p = self.params
        self._h = self._h_prev = p.h_init
        self._a_prev, self._g, self._t = 0.0, p.guide_vane, 0
        return self._obs(), {"h": self._h, "t": 0.0}

    def _decode(self, action) -> tuple[float, float]:
        """(air fraction in [0, 1], guide vane in m) from an action of this variant; ValueError otherwise."""
        if self.variant == "discrete":
            value = np.asarray(action).reshape(-1)
            if value.size != 1 or not np.isfinite(value[0]) or float(value[0]) not in (0.0, 1.0):
                raise ValueError(f"discrete action must be 0 or 1, got {action!r}")
            return float(value[0]), self._g
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != self.action_space.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {self.action_space.shape[0]} finite number(s), got {action!r}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        air = float(a[0]) / 100.0
        g = self._g if self.variant == "continuous" else float(max(a[1], self.params.g_min))
        return air, g

    def step(self, action):
        air, g = self._decode(action)
        p = self.params
        r = float(reward(p, np.array([self._h]), np.array([air]), np.array([self._a_prev]))[0])
        new_h = advance(p, float(self._h), air, float(g))
        self._h_prev, self._h = self._h, new_h
        self._a_prev, self._g = air, g
        self._t += 1
        truncated = self._t >= p.steps
        info = {"h": self._h, "t": self._t * p.sample_time, "air": air, "guide_vane": g}
        return self._obs(), r, False, truncated, info


ENV_IDS = {variant: f"PumpTurbine-{variant.capitalize()}-v0" for variant in VARIANTS}


def register_envs() -> None:
    """gymnasium ids PumpTurbine-{Discrete,Continuous,Extended}-v0 (idempotent)."""
    for variant, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="cugro_ros.core.pump_turbine.env:PumpTurbineEnv",
                         kwargs={"variant": variant})

