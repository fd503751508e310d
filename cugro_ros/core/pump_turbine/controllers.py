"""The thesis's classical controllers as policies, and the searches that find their optimum.

- `Hysteresis(on, off)` (discrete, two-point): full air once h >= on, none once h <= off, otherwise
  keep the previous action.
- `PID(setpoint, kp, ki, kd)` (continuous): u = kp e + ki sum(e) dt + kd (e_t - e_{t-1}) / dt with
  e = h - setpoint (too much water: more air), clipped to [0, 1].

Both run vectorised over many parameter sets at once (`episode_returns`): a controller whose fields
are arrays is a batch, one plant simulation per element, all stepped together, which is what makes
the parameter searches cheap. As policies of the
gymnasium env they take its observation and return its action (`act`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from cugro_ros.core.pump_turbine.plant import PlantParams, advance, reward


@dataclass(frozen=True)
class Hysteresis:
    on: float
    off: float

    def actions(self, h: np.ndarray, h_prev: np.ndarray, a_prev: np.ndarray, state: dict, dt: float) -> np.ndarray:
        return np.where(h >= self.on, 1.0, np.where(h <= self.off, 0.0, a_prev))

    def act(self, obs: np.ndarray) -> int:
        """Discrete env: obs (h_t, a_{t-1} in %) -> action index (0: no air, 1: full air)."""
        h, a_prev = float(obs[0]), float(obs[1]) / 100.0
        return int(self.actions(np.array([h]), np.array([h]), np.array([a_prev]), {}, 1.0)[0] > 0.5)


@dataclass(frozen=True)
class PID:
    setpoint: float
    kp: float
    ki: float = 0.0
    kd: float = 0.0

    def actions(self, h: np.ndarray, h_prev: np.ndarray, a_prev: np.ndarray, state: dict, dt: float) -> np.ndarray:
        e = h - self.setpoint
        state["integral"] = state.get("integral", 0.0) + e * dt
        derivative = (h - h_prev) / dt
        return np.clip(self.kp * e + self.ki * state["integral"] + self.kd * derivative, 0.0, 1.0)

    def act(self, obs: np.ndarray, state: dict, dt: float = 1.0) -> np.ndarray:
        """Continuous env: obs (h_t, h_{t-1}) -> air in % (its own integral in `state`, one per episode)."""
        u = self.actions(np.array([obs[0]]), np.array([obs[1]]), np.zeros(1), state, dt)
        return np.array([100.0 * float(u[0])], dtype=np.float32)


def pick(controller, i: int):
    """Controller `i` of a batch (a controller whose fields are arrays) as a controller of numbers."""
    return type(controller)(**{f.name: float(np.asarray(getattr(controller, f.name))[i])
                               for f in dataclasses.fields(controller)})


def episode_returns(params: PlantParams, policy, size: int = 1) -> np.ndarray:
    """The return of `policy` (anything with `actions(h, h_prev, a_prev, state, dt)`) over one episode
    from h_init, for `size` plants at once; t = 0 .. episode_time, Eq. 48 at every sample."""
    h = np.full(size, params.h_init)
    h_prev, a_prev = h.copy(), np.zeros(size)
    state: dict = {}
    total = np.zeros(size)
    for _ in range(params.steps):
        a = policy.actions(h, h_prev, a_prev, state, params.sample_time)
        total += reward(params, h, a, a_prev)
        h_prev, h = h, advance(params, h, a, params.guide_vane)
        a_prev = a
    return total


def no_action_return(params: PlantParams) -> float:
    return float(episode_returns(params, Hysteresis(on=np.inf, off=-np.inf))[0])


def best_hysteresis(params: PlantParams, step: float = 0.005) -> tuple[Hysteresis, float]:
    """Grid over (on, off) with off < on in [0, h_max], then a finer grid around the best."""
    def search(on_values, off_values):
        on, off = np.meshgrid(on_values, off_values)
        keep = off < on
        batch = Hysteresis(on=on[keep], off=off[keep])
        returns = episode_returns(params, batch, int(keep.sum()))
        i = int(np.argmax(returns))
        return pick(batch, i), float(returns[i])

    best, value = search(np.arange(0.0, params.h_max + step, step), np.arange(0.0, params.h_max, step))
    fine = step / 5
    best, value = max([(best, value), search(np.arange(best.on - step, best.on + step, fine),
                                             np.arange(best.off - step, best.off + step, fine))],
                      key=lambda item: item[1])
    return best, value


def best_pid(params: PlantParams, samples: int = 4000, rounds: int = 6, seed: int = 0) -> tuple[PID, float]:
    """Random search over (setpoint, kp, ki, kd) (log-uniform gains, half of the draws without I and
    without D), then rounds of local perturbation around the best; deterministic for a seed."""
    rng = np.random.default_rng(seed)
    sp = rng.uniform(params.h_crit, params.h_max, samples)
    kp = 10 ** rng.uniform(-1, 3, samples)
    ki = np.where(rng.random(samples) < 0.5, 0.0, 10 ** rng.uniform(-3, 1, samples))
    kd = np.where(rng.random(samples) < 0.5, 0.0, 10 ** rng.uniform(-2, 2, samples))
    batch = PID(setpoint=sp, kp=kp, ki=ki, kd=kd)
    returns = episode_returns(params, batch, samples)
    i = int(np.argmax(returns))
    best, value = pick(batch, i), float(returns[i])
    scale = 0.3
    for _ in range(rounds):
        n = samples // 4
        cand = PID(setpoint=np.clip(best.setpoint + rng.normal(0, 0.02 * scale * 3, n), 0, params.h_max),
                   kp=best.kp * np.exp(rng.normal(0, scale, n)), ki=best.ki * np.exp(rng.normal(0, scale, n)),
                   kd=best.kd * np.exp(rng.normal(0, scale, n)))
        r = episode_returns(params, cand, n)
        j = int(np.argmax(r))
        if r[j] > value:
            best, value = pick(cand, j), float(r[j])
        scale *= 0.6
    return best, value
