"""Small real datasets without training an agent: a scripted gait plus noise, rolled out on MuJoCo.

For tests and quick benchmarks of the learner (the real datasets come from `cugro_ros.runs.collect`).
The scripted policy is an open-loop sine gait a_t = amp * sin(omega t + phase_j), one phase per
joint, whose amplitude depends on the task's goal (so tasks differ), with Gaussian exploration
noise. `behavior_return` is the noise-free gait's mean return and `random_return` a uniform-random
policy's, on the same episode seeds, as `collect.finish_dataset` computes them.
"""

from __future__ import annotations

import numpy as np

from cugro_ros.core.data import Dataset
from cugro_ros.core.simulation import TaskSimulator
from cugro_ros.core.tasks import TaskSpec


def _gait(spec: TaskSpec, act_dim: int, low: np.ndarray, high: np.ndarray):
    goal = float(next((v for v in spec.params.values() if isinstance(v, (int, float))), 0.5))
    amp = 0.3 + 0.3 * min(goal, 2.0)
    phases = np.linspace(0.0, np.pi, act_dim)

    def policy(step: int) -> np.ndarray:
        return np.clip(amp * np.sin(0.6 * step + phases), low, high)

    return policy


def _episode_returns(spec: TaskSpec, act, episodes: int, seed: int) -> list[float]:
    sim = TaskSimulator(spec, seed=seed)
    out: list[float] = []
    try:
        while len(out) < episodes:
            t = sim.step(act(sim))
            if t.done:
                out.append(t.episode_return)
    finally:
        sim.close()
    return out


def scripted_dataset(spec: TaskSpec, steps: int, seed: int = 0, noise: float = 0.3, eval_episodes: int = 2,
                     eval_seed: int = 10_000) -> Dataset:
    """`steps` transitions of the noisy scripted gait on `spec` (episodes reset with seed + e)."""
    sim = TaskSimulator(spec, seed=seed)
    rng = np.random.default_rng(seed)
    low, high = sim.action_low, sim.action_high
    gait = _gait(spec, sim.layout.act_dim, low, high)
    rows = []
    try:
        for _ in range(steps):
            a = np.clip(gait(sim.step_in_episode) + noise * rng.standard_normal(sim.layout.act_dim), low, high)
            rows.append(sim.pack(sim.step(a)))
    finally:
        sim.close()
    f = sim.layout.unpack(np.stack(rows))
    behavior = _episode_returns(spec, lambda s: gait(s.step_in_episode), eval_episodes, eval_seed)
    uniform = np.random.default_rng(eval_seed)
    random = _episode_returns(spec, lambda s: uniform.uniform(low, high), eval_episodes, eval_seed)
    return Dataset(spec=spec, obs=f["obs"].copy(), actions=f["action"].copy(), rewards=f["reward"].copy(),
                   next_obs=f["next_obs"].copy(), terminated=f["terminated"].astype(bool),
                   truncated=f["truncated"].astype(bool), episode=f["episode"].astype(np.int64),
                   step=f["step"].astype(np.int64), behavior_return=float(np.mean(behavior)),
                   random_return=float(np.mean(random)),
                   metadata={"source": "scripted", "noise": noise, "seed": seed})
