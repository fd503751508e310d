"""`AgentLoop`: one off-policy agent, its replay buffer and its warm-up, driven step by step.

Both collection paths drive this object the same way, so they produce the same stream:

    action = loop.act(obs)          # uniform random during warm-up, then the agent's exploration policy
    loop.observe(transition)        # append to the replay buffer; past warm-up, do the update(s)

The in-process collector calls these in a loop around a `TaskSimulator`; the collector node
calls `act` on each `observation` message and `observe` on each `transition` message.

Off-policy agents (SAC, TD3, DQN) learn from uniform minibatches of the buffer (`update(batch)`);
an agent with a `learn(transition)` method (the on-policy and online ones: PPO, TRPO, AC, SARSA,
Q-learning) is handed each transition it produced instead (warm-up transitions are not its own, so
it never sees them). An agent with `end_episode()` is told when an episode ends (per-episode
exploration decay).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cugro_ros.core.agents.replay import Batch, ReplayBuffer
from cugro_ros.core.simulation import Transition


class Agent(Protocol):
    kind: str
    updates: int

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray: ...

    def update(self, batch: Batch) -> dict[str, float]: ...   # or learn(transition), see the module docstring


@dataclass
class LoopStats:
    steps: int = 0
    updates: int = 0
    episodes: int = 0                 # finished episodes
    episode_return: float = 0.0       # running return of the current episode
    last_episode_return: float = float("nan")
    episode_returns: list[float] = field(default_factory=list)
    last_update: dict[str, float] = field(default_factory=dict)
    started: float | None = None       # perf_counter() at the first act()
    warmup_end: float | None = None    # ... when the last warm-up transition was stored
    last_step: float | None = None     # ... when the last transition was stored

    def rates(self, warmup_steps: int) -> dict[str, float]:
        """Steps/s of the warm-up phase, of the learning phase (updates included) and overall."""
        nan = float("nan")
        if self.started is None or self.last_step is None:
            return {"steps_per_s": nan, "warmup_steps_per_s": nan, "learning_steps_per_s": nan}
        warm = min(self.steps, warmup_steps)
        warm_end = self.warmup_end if self.warmup_end is not None else self.last_step

        def rate(n: int, seconds: float) -> float:
            return n / seconds if n > 0 and seconds > 0 else nan

        return {"steps_per_s": rate(self.steps, self.last_step - self.started),
                "warmup_steps_per_s": rate(warm, warm_end - self.started),
                "learning_steps_per_s": rate(self.steps - warm, self.last_step - warm_end)}


class AgentLoop:
    def __init__(self, agent: Agent, obs_dim: int, act_dim: int, action_low, action_high, *, warmup_steps: int,
                 batch_size: int, seed: int, updates_per_step: int = 1, capacity: int = 1024):
        if warmup_steps < 0:
            raise ValueError(f"warmup_steps must be >= 0, got {warmup_steps}")
        if updates_per_step < 0:
            raise ValueError(f"updates_per_step must be >= 0, got {updates_per_step}")
        self.agent = agent
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.action_low = np.asarray(action_low, dtype=np.float64)
        self.action_high = np.asarray(action_high, dtype=np.float64)
        self.warmup_steps = warmup_steps
        self.batch_size = batch_size
        self.updates_per_step = updates_per_step
        self.buffer = ReplayBuffer(obs_dim, act_dim, capacity)
        # Independent streams for warm-up actions and minibatch indices.
        action_seq, sample_seq = np.random.SeedSequence(seed).spawn(2)
        self.action_rng = np.random.default_rng(action_seq)
        self.sample_rng = np.random.default_rng(sample_seq)
        self.stats = LoopStats()

    @property
    def steps(self) -> int:
        return self.stats.steps

    @property
    def warming_up(self) -> bool:
        return self.stats.steps < self.warmup_steps

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action for `obs`: uniform in the bounds during warm-up, then the agent's exploration policy."""
        if self.stats.started is None:
            self.stats.started = time.perf_counter()
        if self.warming_up:
            random_action = getattr(self.agent, "random_action", None)   # a discrete agent: one of its levels
            if random_action is not None:
                return random_action(self.action_rng)
            return self.action_rng.uniform(self.action_low, self.action_high)
        return self.agent.act(np.asarray(obs, dtype=np.float64))

    def observe(self, t: Transition) -> dict[str, float] | None:
        """Store one transition; once `warmup_steps` are stored, do `updates_per_step` updates.

        Returns the last update's losses, or None when no update was made.
        """
        self.buffer.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, t.truncated, t.episode, t.step)
        s = self.stats
        s.steps += 1
        s.last_step = time.perf_counter()
        if s.steps == self.warmup_steps:
            s.warmup_end = s.last_step
        s.episode_return += float(t.reward)
        if t.terminated or t.truncated:
            s.episodes += 1
            s.last_episode_return = s.episode_return
            s.episode_returns.append(s.episode_return)
            s.episode_return = 0.0
            end_episode = getattr(self.agent, "end_episode", None)
            if end_episode is not None:
                end_episode()
        learn = getattr(self.agent, "learn", None)
        if learn is not None:
            if s.steps <= self.warmup_steps:      # a warm-up action: not the agent's own
                return None
            info = learn(t)
            if info is not None:
                s.updates = self.agent.updates
                s.last_update = info
            return info
        if s.steps < max(self.warmup_steps, 1):
            return None
        info = None
        for _ in range(self.updates_per_step):
            info = self.agent.update(self.buffer.sample(self.batch_size, self.sample_rng))
            s.updates += 1
        s.last_update = info or {}
        return info
