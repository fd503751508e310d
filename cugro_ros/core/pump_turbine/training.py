"""Training one of the thesis's agents on the blow-out plant, episode by episode (seed 002, Sec. 3.6).

    result = train("dqn", variant="discrete", episodes=600, seed=0)
    result.episodes_to[0.95]        # first episode whose 15-episode average reached 95 % (None: never)

The env is the thesis's set-up: PumpTurbineEnv in the agent's action space (DQN, Q-learning, SARSA:
discrete; AC, TRPO, PPO: continuous; `extended` for the guide-vane use case), observations normalised
to [-1, 1] by their bounds before the agent sees them ("normalization of the observations ... at an
intermediate level", Fig. 7). The agent is driven by the suite's AgentLoop, as the collector drives it.

Thresholds (Table 6): a fraction p of the way from the no-action return to the optimum,
min + p (max - min), with this plant's own optimum (the best hysteresis controller for the discrete
set-up, the best PID for the continuous ones; `cugro pump-turbine calibrate`) and no-action return.
The training curve is the moving average of the episode returns over 15 episodes (Table 7).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from cugro_ros.core.pump_turbine.env import PumpTurbineEnv
from cugro_ros.core.pump_turbine.plant import PlantParams
from cugro_ros.core.simulation import Transition

THRESHOLDS = (0.90, 0.95, 0.98, 0.99)        # Table 6
WINDOW = 15                                   # Table 7: averaging window length
DISCRETE_AGENTS = ("dqn", "q_learning", "sarsa")
CONTINUOUS_AGENTS = ("ac", "ppo", "trpo")
WARMUP = {"dqn": 64}                          # MATLAB's warm start: one minibatch before DQN updates


def variant_of(kind: str) -> str:
    if kind in DISCRETE_AGENTS:
        return "discrete"
    if kind in CONTINUOUS_AGENTS:
        return "continuous"
    raise ValueError(f"unknown thesis agent {kind!r}; known: {[*DISCRETE_AGENTS, *CONTINUOUS_AGENTS]}")


@lru_cache(maxsize=8)
def reference_returns(variant: str, params: PlantParams | None = None) -> tuple[float, float]:
    """(no-action return, optimum) of `params`: the best hysteresis controller for the discrete set-up,
    the best PID for the continuous one (the extended one is bounded by its continuous optimum)."""
    from cugro_ros.core.pump_turbine.controllers import best_hysteresis, best_pid, no_action_return

    params = params or PlantParams()
    best = best_hysteresis(params)[1] if variant == "discrete" else best_pid(params)[1]
    return no_action_return(params), best


def threshold_returns(variant: str, params: PlantParams | None = None) -> dict[float, float]:
    low, high = reference_returns(variant, params)
    return {p: low + p * (high - low) for p in THRESHOLDS}


def moving_average(returns: list[float] | np.ndarray, window: int = WINDOW) -> np.ndarray:
    """The average of the last `window` episodes at each episode (fewer at the start)."""
    r = np.asarray(returns, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(r)])
    n = np.minimum(np.arange(1, r.size + 1), window)
    return (c[1:] - c[np.arange(1, r.size + 1) - n]) / n


def episodes_to(average: np.ndarray, level: float) -> int | None:
    """First episode (1-based) whose moving average reached `level`; None if none did."""
    hit = np.nonzero(average >= level)[0]
    return int(hit[0]) + 1 if hit.size else None


class NormalisedObservations:
    """Maps the env's observation box onto [-1, 1] (the thesis's intermediate level, Fig. 7)."""

    def __init__(self, env: PumpTurbineEnv):
        self.low = env.observation_space.low.astype(np.float64)
        self.span = np.maximum(env.observation_space.high.astype(np.float64) - self.low, 1e-12)

    def __call__(self, obs) -> np.ndarray:
        return 2.0 * (np.asarray(obs, dtype=np.float64) - self.low) / self.span - 1.0


def make_env(variant: str, guide_vane: float | None = None, h_init: float | None = None,
             sample_time: float = 1.0) -> PumpTurbineEnv:
    return PumpTurbineEnv(variant, guide_vane=guide_vane, h_init=h_init, sample_time=sample_time)


def action_bounds(env: PumpTurbineEnv) -> tuple[np.ndarray, np.ndarray, int]:
    """(low, high, act_dim) as the agents see them: Discrete(n) is the range 0 .. n-1 of its indices."""
    space = env.action_space
    if hasattr(space, "n"):
        return np.zeros(1), np.array([float(space.n - 1)]), 1
    return space.low.astype(np.float64), space.high.astype(np.float64), int(space.shape[0])


@dataclass
class TrainingResult:
    kind: str
    variant: str
    seed: int
    returns: list[float]
    average: np.ndarray
    episodes_to: dict[float, int | None]
    best_average: float
    wall_s: float
    agent: Any = field(repr=False, default=None)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "variant": self.variant, "seed": self.seed, "returns": self.returns,
                "episodes_to": {f"{int(round(p * 100))}": e for p, e in self.episodes_to.items()},
                "best_average": self.best_average, "wall_s": round(self.wall_s, 2)}


def build_agent(kind: str, env: PumpTurbineEnv, overrides: dict[str, Any] | None, seed: int):
    from cugro_ros.core.agents import make_agent, make_config

    low, high, act_dim = action_bounds(env)
    config = make_config(kind, overrides or {}, where=f"{kind} hyperparameters")
    return make_agent(kind, env.observation_space.shape[0], act_dim, low, high, config, seed=seed), config


def run_episode(env: PumpTurbineEnv, act, normalise: NormalisedObservations, on_step=None, episode: int = 0,
                seed: int | None = None) -> float:
    """One full episode with `act(normalised obs) -> action`; `on_step(transition)` sees every step."""
    obs, _ = env.reset(seed=seed)
    total, step = 0.0, 0
    while True:
        o = normalise(obs)
        action = act(o)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        if on_step is not None:
            on_step(Transition(seq=0, episode=episode, step=step, obs=o, action=np.asarray(action, np.float64),
                               reward=float(reward), next_obs=normalise(next_obs), terminated=bool(terminated),
                               truncated=bool(truncated), episode_return=total))
        obs, step = next_obs, step + 1
        if terminated or truncated:
            return total


def train(kind: str, episodes: int, seed: int = 0, overrides: dict[str, Any] | None = None,
          variant: str | None = None, guide_vane: float | None = None, h_init: float | None = None,
          sample_time: float = 1.0, stop_at: float | None = None, progress=None) -> TrainingResult:
    """Train agent `kind` for `episodes` episodes; `stop_at` (a fraction, e.g. 0.99) ends training early
    once the moving average reaches that threshold. `progress(episode, average)` after each episode."""
    from cugro_ros.core.agents import AgentLoop

    variant = variant or variant_of(kind)
    env = make_env(variant, guide_vane, h_init, sample_time)
    normalise = NormalisedObservations(env)
    agent, config = build_agent(kind, env, overrides, seed)
    low, high, act_dim = action_bounds(env)
    loop = AgentLoop(agent, env.observation_space.shape[0], act_dim, low, high, warmup_steps=WARMUP.get(kind, 0),
                     batch_size=config.batch_size, seed=seed, capacity=4096)
    levels = threshold_returns("discrete" if variant == "discrete" else "continuous", env.params)
    stop_level = levels.get(stop_at) if stop_at is not None else None
    returns: list[float] = []
    t0 = time.perf_counter()
    for e in range(episodes):
        returns.append(run_episode(env, loop.act, normalise, loop.observe, episode=e))
        if progress is not None or stop_level is not None:
            average = float(moving_average(returns[-WINDOW:])[-1])
            if progress is not None:
                progress(e + 1, average)
            if stop_level is not None and len(returns) >= WINDOW and average >= stop_level:
                break
    average = moving_average(returns)
    reached = {p: episodes_to(average, level) for p, level in levels.items()}
    return TrainingResult(kind, variant, seed, returns, average, reached, float(average.max()),
                          time.perf_counter() - t0, agent)


def evaluate(agent, variant: str, guide_vane: float | None = None, h_init: float | None = None,
             sample_time: float = 1.0) -> dict[str, Any]:
    """The agent's deterministic policy for one episode (the plant is deterministic): its return and
    the height trajectory, and whether the level stayed between h_crit and h_blow-out once it got there
    (from above, the thesis's blow-out, or from below: an initial height under h_crit fills up)."""
    env = make_env(variant, guide_vane, h_init, sample_time)
    normalise = NormalisedObservations(env)
    heights, air = [env.params.h_init], []

    def on_step(t: Transition) -> None:
        heights.append(env._h)
        air.append(float(np.asarray(t.action).reshape(-1)[0]))

    total = run_episode(env, lambda o: agent.act(o, deterministic=True), normalise, on_step)
    p = env.params
    held, first = band_held(heights, p)
    return {"return": total, "heights": [float(x) for x in heights], "air": air,
            "reached_band_at_s": None if first is None else first * p.sample_time, "held_band": held}


def band_held(heights, params: PlantParams | None = None) -> tuple[bool, int | None]:
    """(did the level stay in [h_crit, h_blow-out) from its first sample there on, that sample's index)."""
    p = params or PlantParams()
    h = np.asarray(heights, dtype=np.float64)
    in_band = (h >= p.h_crit) & (h < p.h_blow_out)        # the target range of Eq. 48 (+1 per step)
    first = np.nonzero(in_band)[0]
    if not first.size:
        return False, None
    return bool(np.all(in_band[first[0]:])), int(first[0])
