"""`ReplayBuffer`: every transition an agent generated, in order, growing as needed.

It is both the agent's replay memory (uniform minibatches for the updates) and the record of
the agent's lifetime that becomes the task's offline dataset (appendix B: "the complete replay
buffer for the entire lifetime of training is saved"), so it never drops anything.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class Batch:
    obs: torch.Tensor        # (B, obs_dim) float32
    actions: torch.Tensor    # (B, act_dim) float32
    rewards: torch.Tensor    # (B, 1)
    next_obs: torch.Tensor   # (B, obs_dim)
    terminated: torch.Tensor  # (B, 1) 1.0 where the episode terminated (no bootstrap); truncation bootstraps


class ReplayBuffer:
    _FIELDS = {"obs": "obs", "actions": "act", "rewards": 1, "next_obs": "obs", "terminated": 1,
               "truncated": 1, "episode": 1, "step": 1}
    _DTYPES = {"terminated": np.bool_, "truncated": np.bool_, "episode": np.int64, "step": np.int64}

    def __init__(self, obs_dim: int, act_dim: int, capacity: int = 1024):
        if capacity < 1:
            raise ValueError(f"replay buffer capacity must be >= 1, got {capacity}")
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.size = 0
        self._arrays = {name: self._empty(name, capacity) for name in self._FIELDS}

    def _empty(self, name: str, rows: int) -> np.ndarray:
        width = self._FIELDS[name]
        dtype = self._DTYPES.get(name, np.float64)
        if width == 1:
            return np.zeros(rows, dtype=dtype)
        return np.zeros((rows, self.obs_dim if width == "obs" else self.act_dim), dtype=dtype)

    def __len__(self) -> int:
        return self.size

    @property
    def capacity(self) -> int:
        return len(self._arrays["rewards"])

    def _grow(self) -> None:
        rows = 2 * self.capacity
        for name, old in self._arrays.items():
            new = self._empty(name, rows)
            new[: self.size] = old[: self.size]
            self._arrays[name] = new

    def add(self, obs, action, reward: float, next_obs, terminated: bool, truncated: bool,
            episode: int, step: int) -> None:
        if self.size == self.capacity:
            self._grow()
        i, a = self.size, self._arrays
        a["obs"][i], a["actions"][i], a["rewards"][i], a["next_obs"][i] = obs, action, reward, next_obs
        a["terminated"][i], a["truncated"][i], a["episode"][i], a["step"][i] = terminated, truncated, episode, step
        self.size += 1

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """A uniform minibatch (with replacement) of the transitions stored so far."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch_size)
        a = self._arrays

        def tensor(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(x, dtype=torch.float32)

        return Batch(tensor(a["obs"][idx]), tensor(a["actions"][idx]), tensor(a["rewards"][idx]).unsqueeze(1),
                     tensor(a["next_obs"][idx]), tensor(a["terminated"][idx]).unsqueeze(1))

    def arrays(self) -> dict[str, np.ndarray]:
        """Copies of the stored rows, field by field (the names of `Dataset`'s fields)."""
        return {name: array[: self.size].copy() for name, array in self._arrays.items()}
