"""Monte-Carlo return targets for the critic, computed per episode, and their per-task normalisation.

G_n = r_n + gamma * G_{n+1} * (1 - cut_n), computed backwards over the dataset's rows.

`cut_n` ends the recursion after row n. It is `terminated or truncated` (the reference code uses
the env's `done`, which includes the time limit), or the next row belonging to another episode, or
row n being the last row. Treating a time-limit truncation as a cut means states near the horizon
get shorter (smaller) returns than a bootstrapped target would give; the reference does the same
and every task has the same horizon, so the bias is shared by all tasks and all methods.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def episode_cuts(terminated: np.ndarray, truncated: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """(N,) bool: True where the return recursion stops after row n."""
    terminated = np.asarray(terminated, dtype=bool)
    cut = terminated | np.asarray(truncated, dtype=bool)
    episode = np.asarray(episode)
    if len(cut):
        cut = cut.copy()
        cut[:-1] |= episode[1:] != episode[:-1]   # a gap in the stream (new episode without a done)
        cut[-1] = True                            # the dataset ends
    return cut


def monte_carlo_returns(rewards: np.ndarray, cuts: np.ndarray, gamma: float) -> np.ndarray:
    """G_n = r_n + gamma * G_{n+1} * (1 - cut_n), float64."""
    rewards = np.asarray(rewards, dtype=np.float64)
    cuts = np.asarray(cuts, dtype=bool)
    out = np.empty_like(rewards)
    running = 0.0
    for n in range(len(rewards) - 1, -1, -1):
        if cuts[n]:
            running = 0.0
        running = rewards[n] + gamma * running
        out[n] = running
    return out


def planned_returns(rewards: np.ndarray, cuts: np.ndarray, next_values: np.ndarray, gamma: float) -> np.ndarray:
    """SfBC in-sample planning: R_n = r_n + gamma * max(R_{n+1}, V(s_{n+1})) * (1 - cut_n).

    `next_values[n]` is V(s_{n+1}) estimated by the current critic with behavior candidates; at a
    cut the bootstrap is dropped, as in `monte_carlo_returns`.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    cuts = np.asarray(cuts, dtype=bool)
    next_values = np.asarray(next_values, dtype=np.float64)
    out = np.empty_like(rewards)
    running = 0.0  # R_{n+1}
    for n in range(len(rewards) - 1, -1, -1):
        future = 0.0 if cuts[n] else max(running, next_values[n])
        running = rewards[n] + gamma * future
        out[n] = running
    return out


@dataclass(frozen=True)
class ReturnStats:
    """Per-task target normalisation: G_tilde = (G - mean) / scale, scale = max(std, std_floor)."""

    mean: float
    scale: float

    @classmethod
    def fit(cls, returns: np.ndarray, std_floor: float) -> ReturnStats:
        returns = np.asarray(returns, dtype=np.float64)
        return cls(float(returns.mean()), float(max(returns.std(), std_floor)))

    def normalize(self, returns: np.ndarray) -> np.ndarray:
        return (np.asarray(returns, dtype=np.float64) - self.mean) / self.scale

    def denormalize(self, values: np.ndarray) -> np.ndarray:
        return np.asarray(values, dtype=np.float64) * self.scale + self.mean

    def to_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "scale": self.scale}

    @classmethod
    def from_dict(cls, data: dict) -> ReturnStats:
        return cls(float(data["mean"]), float(data["scale"]))
