"""Fixed-seed evaluation episodes with batched acting.

`run_episodes` keeps one env per episode (episode e reset with `seed + e`) and steps all unfinished
ones together: one `act_batch` call (one batched diffusion pass for every env's candidates) per time
step. This is a hand-rolled synchronous vector env: gymnasium's SyncVectorEnv would auto-reset
finished envs, while an evaluation episode must stop at its first termination or at the horizon.
`decision_times_ms` times single-state decisions on a real episode (the latency benchmarks).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from cugro_ros.core.evaluation.metrics import normalized_score
from cugro_ros.core.tasks import TaskSpec, make_env


class BatchPolicy(Protocol):
    def act_batch(self, obs: np.ndarray, task_index: int, deterministic: bool = False) -> np.ndarray: ...


def run_episodes(policy: BatchPolicy, spec: TaskSpec, task_index: int, episodes: int, seed: int,
                 deterministic: bool = False) -> list[float]:
    """Returns of `episodes` episodes of `policy` acting as task `task_index` on `spec`'s env."""
    envs = [make_env(spec) for _ in range(episodes)]
    try:
        obs = np.stack([np.asarray(env.reset(seed=seed + e)[0], dtype=np.float64) for e, env in enumerate(envs)])
        returns = np.zeros(episodes)
        active = list(range(episodes))
        while active:
            actions = policy.act_batch(obs[active], task_index, deterministic)
            still = []
            for row, e in enumerate(active):
                o, r, terminated, truncated, _ = envs[e].step(actions[row])
                returns[e] += float(r)
                obs[e] = o
                if not (terminated or truncated):
                    still.append(e)
            active = still
    finally:
        for env in envs:
            env.close()
    return returns.tolist()


def evaluate_policy(policy, episodes: int, seed: int, deterministic: bool = False,
                    tasks: list[int] | None = None) -> dict[str, Any]:
    """Every learned task (or `tasks`) of a `CuGROPolicy`: per-task mean return and normalised score."""
    if episodes < 1 or seed < 0:   # gymnasium refuses a negative reset seed only after the policy loaded
        raise ValueError(f"episodes must be >= 1 and the seed >= 0, got {episodes} episodes from seed {seed}")
    tasks = list(range(policy.num_tasks)) if tasks is None else tasks
    out: dict[str, Any] = {"tasks": [], "returns": [], "scores": [], "episode_returns": [], "seconds": []}
    for k in tasks:
        info = policy.task_info(k)
        policy.reseed(seed, k)   # acting draws are seeded too: the same checkpoint, the same numbers
        start = time.perf_counter()
        rets = run_episodes(policy, info["spec"], k, episodes, seed, deterministic)
        mean = float(np.mean(rets))
        out["tasks"].append(k)
        out["returns"].append(mean)
        out["scores"].append(normalized_score(mean, info["random_return"], info["behavior_return"]))
        out["episode_returns"].append(rets)
        out["seconds"].append(round(time.perf_counter() - start, 3))
    return out


def decision_times_ms(act: Callable[[np.ndarray, int], np.ndarray], spec: TaskSpec, task_index: int,
                      decisions: int, warmup: int = 20) -> list[float]:
    """ms per single-state decision `act(obs, task_index)` on the states of a real episode of `spec` (the
    policy's own rollout, reset with seeds 0, 1, ...), the first `warmup` decisions dropped."""
    env = make_env(spec)
    obs, _ = env.reset(seed=0)
    out = []
    try:
        for i in range(decisions + warmup):
            t0 = time.perf_counter()
            action = act(obs, task_index)
            if i >= warmup:
                out.append((time.perf_counter() - t0) * 1e3)
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                obs, _ = env.reset(seed=i)
    finally:
        env.close()
    return out


def percentile(values: list[float], q: float) -> float:
    """The q-th percentile (0..100) by nearest rank, as the latency benchmarks report it."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q / 100 * (len(ordered) - 1))))]

