"""Behavior-data collection (appendix B): train an agent from scratch on a task, keep its whole stream.

The dataset of a task is every transition its agent generated over its lifetime, in order
(uniform-random warm-up steps included), plus two reference returns for normalising scores:

- `behavior_return`: the trained agent's deterministic policy, mean over `eval_episodes`
  episodes on a separate `TaskSimulator` seeded with `eval_seed` (episode e uses eval_seed + e);
- `random_return`: a uniform-random policy on the same episode seeds.

`collect_task` is the in-process path; the collector node drives the same `AgentLoop` over
topics and finishes with the same `finish_dataset`. Step budgets and hyperparameters come from
profiles `config/collect_<name>.yaml` (see docs/collection.md).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cugro_ros.core.agents import AgentLoop, agent_kinds, make_agent, make_config, resolve_agent
from cugro_ros.core.agents import config_dict as agent_config_dict
from cugro_ros.core.data import Dataset, DatasetError
from cugro_ros.core.data.mcap_io import dataset_file_name, dataset_info, read_dataset, write_dataset
from cugro_ros.core.profiles import ConfigError, build_dataclass, find_profile
from cugro_ros.core.progress import ProgressLog
from cugro_ros.core.simulation import TaskSimulator
from cugro_ros.core.tasks import TaskSpec


@dataclass
class CollectConfig:
    steps: int = 25_000            # environment steps per task = dataset size (paper: 1M)
    warmup_steps: int = 5_000      # uniform-random actions, no updates, for the first N steps
    agent: str = "auto"            # auto: td3 for halfcheetah_vel, sac for the other families (paper)
    updates_per_step: int = 1      # gradient updates per env step once past warm-up
    eval_episodes: int = 10        # episodes for behavior_return / random_return
    eval_seed: int = 1_000_000     # episode e of the evaluation is reset with eval_seed + e
    sac: dict[str, Any] = field(default_factory=dict)  # SACConfig overrides
    td3: dict[str, Any] = field(default_factory=dict)  # TD3Config overrides
    gac: dict[str, Any] = field(default_factory=dict)  # GACConfig overrides (seed 001)
    dqn: dict[str, Any] = field(default_factory=dict)  # DQNConfig overrides (seed 002; 1-D actions)
    q_learning: dict[str, Any] = field(default_factory=dict)  # QLearningConfig overrides
    sarsa: dict[str, Any] = field(default_factory=dict)  # SARSAConfig overrides
    ac: dict[str, Any] = field(default_factory=dict)   # ACConfig overrides
    ppo: dict[str, Any] = field(default_factory=dict)  # PPOConfig overrides
    trpo: dict[str, Any] = field(default_factory=dict)  # TRPOConfig overrides
    pid: dict[str, Any] = field(default_factory=dict)  # PIDAgentConfig overrides (pump_turbine only)
    hysteresis: dict[str, Any] = field(default_factory=dict)  # HysteresisAgentConfig overrides (pump_turbine)
    name: str = "custom"           # profile name, recorded in the metadata

    def validate(self, where: str = "collect config") -> CollectConfig:
        for name in ("steps", "warmup_steps", "updates_per_step", "eval_episodes", "eval_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{where}: '{name}' must be an integer, got {value!r}")
        if self.steps < 1:
            raise ConfigError(f"{where}: 'steps' must be >= 1, got {self.steps}")
        for name in ("warmup_steps", "updates_per_step", "eval_seed"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{where}: '{name}' must be >= 0, got {getattr(self, name)}")
        if self.eval_episodes < 1:
            raise ConfigError(f"{where}: 'eval_episodes' must be >= 1, got {self.eval_episodes}")
        if not isinstance(self.name, str):
            raise ConfigError(f"{where}: 'name' must be a string, got {self.name!r}")
        if self.agent != "auto" and self.agent not in agent_kinds():
            raise ConfigError(f"{where}: 'agent' must be auto or one of {sorted(agent_kinds())}, got {self.agent!r}")
        for kind in agent_kinds():
            if not isinstance(getattr(self, kind), dict):
                raise ConfigError(f"{where}: '{kind}' must be a mapping of hyperparameters")
            try:
                make_config(kind, getattr(self, kind), where=f"{where}: '{kind}'")
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
        if self.warmup_steps > self.steps:   # the run would end inside the warm-up: the rest of it never happens
            raise ConfigError(f"{where}: warmup_steps={self.warmup_steps} has no effect past steps={self.steps} (every "
                              "step would be a uniform-random warm-up step, the agent never updated); set "
                              "warmup_steps <= steps")
        return self

    def replace(self, **changes: Any) -> CollectConfig:
        """A copy with `changes` (None values ignored), validated; a refusal names the profile and the changes."""
        given = {k: v for k, v in changes.items() if v is not None}
        data = {**asdict(self), **given}
        where = f"collection profile '{self.name}'" + (" with " + ", ".join(f"{k}={v}" for k, v in given.items())
                                                       if given else "")
        return CollectConfig(**data).validate(where)

    def agent_setup(self, family: str):
        """(agent kind, hyperparameter dataclass) for a task of `family`."""
        kind = resolve_agent(self.agent, family)
        return kind, make_config(kind, getattr(self, kind))


def config_from_dict(data: Any, where: str) -> CollectConfig:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: a collection profile must be a mapping, got {type(data).__name__}")
    data = {k: ({} if k in agent_kinds() and v is None else v) for k, v in data.items()}  # `sac:` left empty
    return build_dataclass(CollectConfig, data, where).validate(where)


def profile_path(profile: str | os.PathLike) -> Path:
    """A profile name (`cpu` -> config/collect_cpu.yaml, also the installed share/ copy) or a YAML path."""
    return find_profile("collect", profile)


def load_profile(profile: str | os.PathLike) -> CollectConfig:
    import yaml

    path = profile_path(profile)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"collection profile {path} is not valid YAML: {exc}") from exc
    if isinstance(data, dict) and "name" not in data:
        data = {**data, "name": path.stem.removeprefix("collect_")}
    return config_from_dict(data, where=str(path))


def task_seed(base_seed: int, index: int) -> int:
    """The agent's seed for task `index` of a run with `base_seed` (network init, noise, minibatches).

    The env is seeded with `base_seed` itself for every task (episode e is reset with base_seed + e),
    as the simulator node does with its `seed` parameter: a collector node and a simulator node
    both given seed S produce exactly the stream of `collect_task(spec, config, S)`.
    """
    return base_seed + 100_000 * index


# --------------------------------------------------------------------------------------------
# The agent loop of one task, and its evaluation


def build_loop(spec: TaskSpec, config: CollectConfig, seed: int, obs_dim: int, act_dim: int,
               action_low, action_high) -> AgentLoop:
    kind, agent_config = config.agent_setup(spec.family)
    agent = make_agent(kind, obs_dim, act_dim, action_low, action_high, agent_config, seed=seed)
    return AgentLoop(agent, obs_dim, act_dim, action_low, action_high, warmup_steps=config.warmup_steps,
                     batch_size=agent_config.batch_size, seed=seed, updates_per_step=config.updates_per_step,
                     capacity=config.steps)


def build_loop_for(spec: TaskSpec, config: CollectConfig, base_seed: int) -> AgentLoop:
    """The loop of task `spec` in a run with `base_seed`, dimensions and bounds read from its env."""
    sim = TaskSimulator(spec, seed=base_seed)
    try:
        return build_loop(spec, config, task_seed(base_seed, spec.index), sim.layout.obs_dim, sim.layout.act_dim,
                          sim.action_low, sim.action_high)
    finally:
        sim.close()


Policy = Callable[[np.ndarray], np.ndarray]


class Evaluation:
    """Full episodes of `policy` on a fresh simulator (episode e reset with seed + e), steppable in slices.

    `advance(n)` does at most n env steps, so that a node can run an evaluation from a timer
    without blocking its executor; `evaluate_returns` runs one to the end.
    """

    def __init__(self, spec: TaskSpec, policy: Policy, episodes: int, seed: int):
        self.policy, self.episodes = policy, episodes
        self.sim: TaskSimulator | None = TaskSimulator(spec, seed=seed)
        self.returns: list[float] = []

    @property
    def done(self) -> bool:
        return len(self.returns) >= self.episodes

    def advance(self, max_steps: int) -> bool:
        """Step up to `max_steps`; True once `episodes` episodes are finished (the env is then closed)."""
        for _ in range(max_steps):
            if self.done:
                break
            t = self.sim.step(self.policy(self.sim.obs))
            if t.done:
                self.returns.append(t.episode_return)
        if self.done:
            self.close()
        return self.done

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None


def evaluate_returns(spec: TaskSpec, policy: Policy, episodes: int, seed: int) -> list[float]:
    """Returns of `episodes` full episodes of `policy` on a fresh simulator (episode e: seed + e)."""
    return evaluate_returns_of(Evaluation(spec, policy, episodes, seed))


def evaluate_returns_of(evaluation: Evaluation) -> list[float]:
    """Run `evaluation` to the end; its episode returns."""
    try:
        while not evaluation.advance(10_000):
            pass
    finally:
        evaluation.close()
    return evaluation.returns


def uniform_policy(action_low, action_high, seed: int) -> Policy:
    """Actions drawn uniformly in the bounds, from `np.random.default_rng(seed)`."""
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(action_low, action_high)


def reference_evaluations(spec: TaskSpec, loop: AgentLoop, config: CollectConfig) -> tuple[Evaluation, Evaluation]:
    """The two evaluations of a finished task: the agent's deterministic policy, and a uniform-random one."""
    behavior = Evaluation(spec, lambda o: loop.agent.act(o, deterministic=True), config.eval_episodes,
                          config.eval_seed)
    random = Evaluation(spec, uniform_policy(loop.action_low, loop.action_high, config.eval_seed),
                        config.eval_episodes, config.eval_seed)
    return behavior, random


def finish_dataset(spec: TaskSpec, loop: AgentLoop, config: CollectConfig, seed: int, wall_time_s: float,
                   source: str, extra: dict[str, Any] | None = None,
                   returns: tuple[list[float], list[float]] | None = None) -> Dataset:
    """Wrap the loop's replay stream as a Dataset with its behavior and random returns.

    `seed` is the run's base seed (the agent's is `task_seed(seed, spec.index)`). `returns`:
    (behavior, random) episode returns of `reference_evaluations` already run; if None they are
    run here.
    """
    if returns is None:
        evaluations = reference_evaluations(spec, loop, config)
        returns = tuple(evaluate_returns_of(e) for e in evaluations)
    behavior, random = returns
    kind, agent_config = config.agent_setup(spec.family)
    arrays = loop.buffer.arrays()
    metadata = {
        "source": source,
        "profile": config.name,
        "agent": kind,
        "hyperparameters": agent_config_dict(agent_config),
        "steps": loop.steps,
        "warmup_steps": config.warmup_steps,
        "updates": loop.stats.updates,
        "updates_per_step": config.updates_per_step,
        "seed": seed,
        "agent_seed": task_seed(seed, spec.index),
        "episodes": loop.stats.episodes,
        "eval_episodes": config.eval_episodes,
        "eval_seed": config.eval_seed,
        "behavior_returns": behavior,
        "random_returns": random,
        "train_last_episode_return": loop.stats.last_episode_return,
        "wall_time_s": wall_time_s,
        **loop.stats.rates(config.warmup_steps),
        **(extra or {}),
    }
    return Dataset(spec=spec, obs=arrays["obs"], actions=arrays["actions"], rewards=arrays["rewards"],
                   next_obs=arrays["next_obs"], terminated=arrays["terminated"], truncated=arrays["truncated"],
                   episode=arrays["episode"], step=arrays["step"], behavior_return=float(np.mean(behavior)),
                   random_return=float(np.mean(random)), metadata=metadata)


# --------------------------------------------------------------------------------------------
# Progress


PROGRESS_PERIOD_S = 10.0   # seconds between progress lines when not on a terminal


def report_step(bar, loop: AgentLoop) -> None:
    """A `ProgressLog` bar at the loop's step count, with its last episode return and update count."""
    stats = loop.stats
    bar.set_postfix(ep_return=round(stats.last_episode_return, 1), updates=stats.updates, refresh=False)
    bar.update(loop.steps - bar.n)


# --------------------------------------------------------------------------------------------
# In-process collection


def collect_task(spec: TaskSpec, config: CollectConfig, seed: int, progress: ProgressLog | None = None) -> Dataset:
    """Train an agent from scratch for `config.steps` steps on `spec`; its whole stream is the dataset.

    The env is seeded with `seed`, the agent with `task_seed(seed, spec.index)`; `progress` shows the steps.
    """
    started = time.perf_counter()
    sim = TaskSimulator(spec, seed=seed)
    loop = build_loop(spec, config, task_seed(seed, spec.index), sim.layout.obs_dim, sim.layout.act_dim,
                      sim.action_low, sim.action_high)
    bar = progress.bar(config.steps, spec.describe(), unit="steps") if progress is not None else None
    try:
        for _ in range(config.steps):
            loop.observe(sim.step(loop.act(sim.obs)))
            if bar is not None:
                report_step(bar, loop)
    finally:
        sim.close()
        if bar is not None:
            bar.close()
    return finish_dataset(spec, loop, config, seed, time.perf_counter() - started, source="cugro collect")


# --------------------------------------------------------------------------------------------
# Files: the single place that decides the dataset file format


def save_dataset(dataset: Dataset, out_dir: str | os.PathLike) -> Path:
    """Write `dataset` into `out_dir` as the project's MCAP dataset file; returns its path.

    The file is the one the recorder writes (core/data/mcap_io.py, docs/datasets.md), named
    `task<index>_<family>.mcap`; an existing file of that name is replaced. The collection
    metadata (agent, hyperparameters, seeds, per-episode returns...) is stored as the file's
    `user_metadata`: `collection_metadata(path)` reads it back.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return write_dataset(out / dataset_file_name(dataset.spec), dataset, overwrite=True)


def load_dataset(path: str | os.PathLike) -> Dataset:
    """A collected dataset file, validated, with `metadata` = its collection metadata."""
    dataset = read_dataset(path)
    dataset.metadata = {**dataset.metadata, **collection_metadata(path)}
    return dataset


def collection_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """What `finish_dataset` recorded (agent, hyperparameters, seeds, returns, wall time) for a file."""
    meta = dataset_info(path)["metadata"].get("cugro_dataset", {})
    user = meta.get("user_metadata", {})
    if not isinstance(user, dict):
        raise DatasetError(f"{path}: user_metadata is not a JSON object")
    return user


# --------------------------------------------------------------------------------------------
# Several tasks, optionally in parallel processes


def _collect_job(spec_json: str, config: dict[str, Any], seed: int, out_dir: str, show_bar: bool) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    spec = TaskSpec.from_json(spec_json)
    log = ProgressLog(bars="tqdm" if show_bar else "lines", every_s=PROGRESS_PERIOD_S)
    dataset = collect_task(spec, CollectConfig(**config), seed, progress=log)
    path = save_dataset(dataset, out_dir)
    return {"path": str(path), "task": spec.describe(), "transitions": len(dataset), "agent": dataset.metadata["agent"],
            "behavior_return": dataset.behavior_return, "random_return": dataset.random_return,
            "wall_time_s": dataset.metadata["wall_time_s"]}


def collect_tasks(specs: Sequence[TaskSpec], config: CollectConfig, base_seed: int, out_dir: str | os.PathLike,
                  jobs: int = 1, on_done: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Collect every task (env seed `base_seed`, agent seed `task_seed(base_seed, index)`) into `out_dir`.

    `jobs > 1` runs tasks in that many spawned processes with one torch thread each.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    config.validate()
    args = [(s.to_json(), asdict(config), base_seed, str(out_dir)) for s in specs]
    results: list[dict[str, Any]] = []
    if jobs == 1:
        for a in args:
            results.append(_collect_job(*a, show_bar=sys.stderr.isatty()))
            if on_done:
                on_done(results[-1])
        return results
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_collect_job, *a, False) for a in args]
        for future in futures:
            results.append(future.result())
            if on_done:
                on_done(results[-1])
    return results
