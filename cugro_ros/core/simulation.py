"""`TaskSimulator`: one task env stepped transition by transition, ROS-free.

The simulator node, the in-process collector and every test rollout use this class, so that a
rollout over topics and one in process give the same transitions for the same seed: episode e
is reset with seed `seed + e`, and an episode ends at termination or at the task's horizon,
after which the next episode starts on the next step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cugro_ros.core.tasks import TaskSpec, make_env, step_seconds
from cugro_ros.core.transition import TransitionLayout


class ActionError(ValueError):
    """An action was rejected (wrong length, not finite, or out of bounds with clipping off).

    `reason` is one of ACTION_REJECT_REASONS, so that callers can count rejections by kind.
    """

    def __init__(self, message: str, reason: str = "invalid"):
        super().__init__(message)
        self.reason = reason


# The reasons `TaskSimulator.check_action` gives, in the order it checks them.
ACTION_REJECT_REASONS = ("wrong_length", "not_finite", "out_of_bounds")


@dataclass
class Transition:
    seq: int
    episode: int
    step: int
    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    terminated: bool
    truncated: bool
    episode_return: float  # running return of the episode, this step included

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated


class SimulationDiverged(ArithmeticError):
    """The env returned a NaN/inf observation or reward; the step is dropped and a new episode started."""


class TaskSimulator:
    def __init__(self, spec: TaskSpec, seed: int = 0, clip_actions: bool = False):
        self.spec = spec
        self.seed = seed
        self.clip_actions = clip_actions
        self.env = make_env(spec)
        self.action_low = self.env.action_space.low.astype(np.float64)
        self.action_high = self.env.action_space.high.astype(np.float64)
        self.dt = step_seconds(spec, self.env)  # simulated seconds per step (MuJoCo: frame_skip * timestep)
        self.layout = TransitionLayout(int(np.prod(self.env.observation_space.shape)),
                                       int(np.prod(self.env.action_space.shape)))
        self.seq = 0
        self.episode = -1
        self.step_in_episode = 0
        self.episode_return = 0.0
        self.obs = self._new_episode()

    def _new_episode(self) -> np.ndarray:
        self.episode += 1
        self.step_in_episode = 0
        self.episode_return = 0.0
        obs, _ = self.env.reset(seed=self.seed + self.episode)
        self.obs = np.asarray(obs, dtype=np.float64)
        return self.obs

    def check_action(self, action) -> np.ndarray:
        """The action as float64, validated; clipped to bounds if `clip_actions`. Raises ActionError."""
        a = np.asarray(action, dtype=np.float64).ravel()
        if a.shape != (self.layout.act_dim,):
            raise ActionError(f"action has {a.size} values, {self.spec.env_id} takes {self.layout.act_dim}",
                              "wrong_length")
        if not np.all(np.isfinite(a)):
            raise ActionError("action contains NaN or inf", "not_finite")
        if self.clip_actions:
            return np.clip(a, self.action_low, self.action_high)
        if np.any(a < self.action_low) or np.any(a > self.action_high):
            raise ActionError(f"action {a.tolist()} is outside the bounds [{self.action_low.min()}, "
                              f"{self.action_high.max()}]", "out_of_bounds")
        return a

    def step(self, action) -> Transition:
        """Apply one (validated) action; at an episode's end the next one is started."""
        a = self.check_action(action)
        next_obs, reward, terminated, truncated, _ = self.env.step(a)
        next_obs = np.asarray(next_obs, dtype=np.float64)
        if not (np.all(np.isfinite(next_obs)) and np.isfinite(reward)):
            # Nothing non-finite may leave the simulator: this step is dropped, the episode restarted.
            episode, step = self.episode, self.step_in_episode
            self._new_episode()
            raise SimulationDiverged(f"{self.spec.env_id} diverged at episode {episode} step {step} (NaN/inf "
                                     f"observation or reward): step dropped, episode {self.episode} started")
        self.episode_return += float(reward)
        t = Transition(self.seq, self.episode, self.step_in_episode, self.obs, a, float(reward), next_obs,
                       bool(terminated), bool(truncated), self.episode_return)
        self.seq += 1
        self.step_in_episode += 1
        self.obs = next_obs
        if t.done:
            self._new_episode()
        return t

    def pack(self, t: Transition) -> np.ndarray:
        return self.layout.pack(seq=t.seq, episode=t.episode, step=t.step, obs=t.obs, action=t.action,
                                reward=t.reward, next_obs=t.next_obs, terminated=t.terminated,
                                truncated=t.truncated)

    def close(self) -> None:
        self.env.close()
