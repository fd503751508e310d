"""Classical controllers as behaviour policies of a collection: the pump-turbine PID and hysteresis
controllers (seed 002).

They do not learn (`update` does nothing): the dataset is the calibrated controller's closed loop
with Gaussian exploration noise on its air command, which is what offline RL needs from a fixed
controller (its own actions alone would cover one trajectory). Deterministic acting (the
collection's behaviour return) is the controller itself.

The PID is the best one of core/pump_turbine/calibration.py, which has no integral term, so it needs
no state between steps: e = h_t - setpoint, u = kp e + kd (h_t - h_{t-1}) / dt. The hysteresis
controller's memory (was the air on?) is not in the continuous observation (h_t, h_{t-1}), but the
level's direction is: between the thresholds it keeps blowing while the level falls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cugro_ros.core.pump_turbine.controllers import PID, Hysteresis


@dataclass(frozen=True)
class PIDAgentConfig:
    # The best PID of the calibrated plant (`cugro pump-turbine calibrate`), to full precision: the
    # optimum is sharp (setpoint 0.3308 instead of 0.33076 returns 89.8 instead of 92.7).
    setpoint: float = 0.3307599757619031     # m
    kp: float = 996.0974749983444            # 1/m
    kd: float = 0.01996889882837418          # s/m
    sample_time: float = 1.0        # s, the plant's
    noise_std: float = 10.0         # % air, exploration noise while collecting
    batch_size: int = 1             # the loop samples its buffer for `update`, which ignores it

    def __post_init__(self) -> None:
        if not (0.0 <= self.setpoint and self.sample_time > 0 and self.noise_std >= 0 and self.batch_size >= 1):
            raise ValueError(f"pid: setpoint >= 0, sample_time > 0, noise_std >= 0, batch_size >= 1 needed, got {self}")


@dataclass(frozen=True)
class HysteresisAgentConfig:
    on: float = 0.455               # m: full air from here up (the calibrated optimum)
    off: float = 0.24               # m: no air from here down
    noise_std: float = 10.0         # % air, exploration noise while collecting
    batch_size: int = 1

    def __post_init__(self) -> None:
        if not (0.0 <= self.off < self.on and self.noise_std >= 0 and self.batch_size >= 1):
            raise ValueError(f"hysteresis: 0 <= off < on, noise_std >= 0, batch_size >= 1 needed, got {self}")


class _PlantController:
    """What both controllers share: the plant's dimensions checked, exploration noise on the air
    command, no learning. Subclasses give `air(h, h_prev)` in [0, 1] (core/pump_turbine/controllers.py)."""

    kind = ""

    def __init__(self, obs_dim: int, act_dim: int, action_low, action_high, config, seed: int = 0):
        if (obs_dim, act_dim) != (2, 1):
            raise ValueError(f"the {self.kind} agent controls the pump-turbine plant (observation (h_t, h_t-1), "
                             f"one air action); got observation dim {obs_dim}, action dim {act_dim}")
        self.config = config
        self.low, self.high = np.asarray(action_low, float), np.asarray(action_high, float)
        self.rng = np.random.default_rng(seed)
        self.updates = 0

    def air(self, h: float, h_prev: float) -> float:
        raise NotImplementedError

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        u = 100.0 * self.air(float(obs[0]), float(obs[1]))
        if not deterministic and self.config.noise_std > 0:
            u += float(self.rng.normal(0.0, self.config.noise_std))
        return np.clip(np.array([u]), self.low, self.high)

    def update(self, batch) -> dict[str, float]:
        return {}


class PIDAgent(_PlantController):
    kind = "pid"

    def __init__(self, obs_dim: int, act_dim: int, action_low, action_high, config: PIDAgentConfig | None = None,
                 seed: int = 0):
        super().__init__(obs_dim, act_dim, action_low, action_high, config or PIDAgentConfig(), seed)
        c = self.config
        self.law = PID(setpoint=c.setpoint, kp=c.kp, ki=0.0, kd=c.kd)

    def air(self, h: float, h_prev: float) -> float:
        return float(self.law.actions(np.array([h]), np.array([h_prev]), np.zeros(1), {}, self.config.sample_time)[0])


class HysteresisAgent(_PlantController):
    kind = "hysteresis"

    def __init__(self, obs_dim: int, act_dim: int, action_low, action_high,
                 config: HysteresisAgentConfig | None = None, seed: int = 0):
        super().__init__(obs_dim, act_dim, action_low, action_high, config or HysteresisAgentConfig(), seed)
        self.law = Hysteresis(on=self.config.on, off=self.config.off)

    def air(self, h: float, h_prev: float) -> float:
        was_on = 1.0 if h < h_prev else 0.0       # the level falls only while the air is on
        return float(self.law.actions(np.array([h]), np.array([h_prev]), np.array([was_on]), {}, 1.0)[0])
