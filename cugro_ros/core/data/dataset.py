"""`Dataset`: the interface between data collection/recording and learning.

"Arrays + task spec": one task's transitions as numpy arrays, the spec they came from, and the
returns used to normalise scores (behavior agent's final evaluation return, uniform-random
policy's return).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cugro_ros.core.tasks import TaskSpec


class DatasetError(ValueError):
    """A dataset (file or arrays) is malformed; the message names the file and the problem."""


@dataclass
class Dataset:
    spec: TaskSpec
    obs: np.ndarray          # (N, obs_dim) float64
    actions: np.ndarray      # (N, act_dim) float64
    rewards: np.ndarray      # (N,) float64
    next_obs: np.ndarray     # (N, obs_dim) float64
    terminated: np.ndarray   # (N,) bool
    truncated: np.ndarray    # (N,) bool
    episode: np.ndarray      # (N,) int64
    step: np.ndarray         # (N,) int64
    behavior_return: float = float("nan")
    random_return: float = float("nan")
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.rewards)
        for name in ("obs", "actions", "next_obs", "terminated", "truncated", "episode", "step"):
            if len(getattr(self, name)) != n:
                raise DatasetError(f"dataset field '{name}' has {len(getattr(self, name))} rows, rewards has {n}")
        if self.obs.ndim != 2 or self.next_obs.shape != self.obs.shape or self.actions.ndim != 2:
            raise DatasetError(f"dataset shapes obs {self.obs.shape}, next_obs {self.next_obs.shape}, "
                               f"actions {self.actions.shape} are inconsistent")

    def __len__(self) -> int:
        return len(self.rewards)

    @property
    def obs_dim(self) -> int:
        return self.obs.shape[1]

    @property
    def act_dim(self) -> int:
        return self.actions.shape[1]
