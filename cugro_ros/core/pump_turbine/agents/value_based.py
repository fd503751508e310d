"""What the thesis's value-based agents (seed 002, Sec. 2.2.1) share: a discrete action set,
epsilon-greedy exploration with decay (Eqs. 16-17) and the two Q-critic layouts of Sec. 3.5.1.

Discrete actions travel as action *values* (one number per action dimension), as every
transition of the suite does: an agent built for gymnasium's Discrete(n) acts with the values
0 .. n-1 (its indices), one built for a Box acts with `levels` inside the bounds (by default the
two ends of a one-dimensional Box: 0 % and 100 % air on the pump-turbine family, the thesis's
discrete action set, Eq. 43). A stored action maps back to the nearest level.

Critic layouts (the parameter counts of Tables 3 and 4 are reproduced exactly; `test_agents_value_based`
pins them):
- `q1`, Q-value critic 1 (Fig. 9): Q(s, a) with one output. The observation path (two layers of
  N_c1 = 2 N) and the action path (two layers of N_c2 = N) are concatenated (N_c3 = 3 N), then
  one hidden layer of 2 N and the output: 11 N^2 + 15 N + 1 parameters (NN1.4, N = 8: 825).
- `q2`, Q-value critic 2 (Fig. 10): the observation -> two hidden layers of N_c -> one output per
  discrete action: N_c^2 + 6 N_c + 2 parameters for two actions (NN2.4, N_c = 32: 1,218).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from cugro_ros.core.agents.networks import mlp, seeded_init

LAYOUTS = ("q1", "q2")


class QCritic1(nn.Module):
    """Q(s, a) -> (B, 1): separate observation and action paths, concatenated (Fig. 9)."""

    def __init__(self, obs_dim: int, act_dim: int, n: int):
        super().__init__()
        self.obs_path = nn.Sequential(nn.Linear(obs_dim, 2 * n), nn.ReLU(), nn.Linear(2 * n, 2 * n), nn.ReLU())
        self.act_path = nn.Sequential(nn.Linear(act_dim, n), nn.ReLU(), nn.Linear(n, n), nn.ReLU())
        self.merged = nn.Sequential(nn.Linear(3 * n, 2 * n), nn.ReLU(), nn.Linear(2 * n, 1))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.merged(torch.cat([self.obs_path(obs), self.act_path(action)], dim=1))


class QValues:
    """Q(s, .) for every discrete action, whichever layout computes it: (B, n_actions)."""

    def __init__(self, layout: str, obs_dim: int, n_actions: int, width: int, action_codes: torch.Tensor):
        if layout not in LAYOUTS:
            raise ValueError(f"critic layout must be one of {list(LAYOUTS)}, got {layout!r}")
        self.layout = layout
        self.n_actions = n_actions
        self.codes = action_codes       # (n_actions, act_dim): what critic 1 reads as the action input
        self.net: nn.Module = (QCritic1(obs_dim, action_codes.shape[1], width) if layout == "q1"
                               else mlp(obs_dim, n_actions, (width, width)))

    def __call__(self, net: nn.Module, obs: torch.Tensor) -> torch.Tensor:
        if self.layout == "q2":
            return net(obs)
        b = obs.shape[0]
        rep_obs = obs.repeat_interleave(self.n_actions, dim=0)             # (B * n, obs_dim)
        codes = self.codes.repeat(b, 1)                                     # (B * n, act_dim)
        return net(rep_obs, codes).reshape(b, self.n_actions)


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


@dataclass(frozen=True)
class EpsilonGreedy:
    """epsilon-greedy (Eq. 16) with the decay of Eq. 17: epsilon <- epsilon (1 - decay) while above the
    minimum. `per` says when a decay step happens: every env step (MATLAB's Reinforcement Learning
    Toolbox, which the thesis ran, decays per step) or every episode (the thesis's text)."""

    start: float = 0.5
    decay: float = 1e-4
    minimum: float = 0.001
    per: str = "step"

    def __post_init__(self) -> None:
        if not (0.0 <= self.minimum <= 1.0 and 0.0 <= self.start <= 1.0 and 0.0 <= self.decay < 1.0):
            raise ValueError(f"epsilon-greedy: start, minimum in [0, 1] and decay in [0, 1) needed, got {self}")
        if self.per not in ("step", "episode"):
            raise ValueError(f"epsilon decay 'per' must be step or episode, got {self.per!r}")

    def after(self, epsilon: float) -> float:
        """Eq. 17."""
        return epsilon * (1.0 - self.decay) if epsilon > self.minimum else epsilon


class DiscreteActions:
    """The action set of a value-based agent: index <-> action value (see the module docstring)."""

    def __init__(self, act_dim: int, action_low, action_high, levels=None):
        low = np.asarray(action_low, dtype=np.float64).reshape(-1)
        high = np.asarray(action_high, dtype=np.float64).reshape(-1)
        if act_dim != 1 or low.size != 1:
            raise ValueError(f"value-based agents act on one action dimension, got {act_dim}")
        if levels is None:
            levels = (float(low[0]), float(high[0]))
        self.values = np.asarray(levels, dtype=np.float64).reshape(-1)
        if self.values.size < 2 or not np.all(np.isfinite(self.values)) or np.any(np.diff(self.values) <= 0):
            raise ValueError(f"discrete action levels must be >= 2 increasing finite numbers, got {levels}")
        if self.values[0] < low[0] or self.values[-1] > high[0]:
            raise ValueError(f"discrete action levels {self.values.tolist()} lie outside the bounds "
                             f"[{low[0]}, {high[0]}]")
        self.n = self.values.size
        span = max(float(self.values[-1] - self.values[0]), 1e-12)
        # what critic 1 reads: each level scaled to [-1, 1] (the thesis normalises the network inputs)
        codes = 2.0 * (self.values - self.values[0]) / span - 1.0
        self.codes = torch.as_tensor(codes[:, None], dtype=torch.float32)

    def random(self, rng: np.random.Generator) -> np.ndarray:
        """A uniformly random level (warm-up and exploration draws)."""
        return self.value(int(rng.integers(self.n)))

    def value(self, index: int) -> np.ndarray:
        return np.array([self.values[index]])

    def indices(self, actions: torch.Tensor) -> torch.Tensor:
        """(B, 1) stored action values -> (B,) indices of the nearest level."""
        levels = torch.as_tensor(self.values, dtype=actions.dtype)
        return (actions.reshape(-1, 1) - levels[None, :]).abs().argmin(dim=1)


class ValueBasedAgent:
    """The acting and the critic of DQN, Q-learning and SARSA: epsilon-greedy over the Q-values of
    `config.layout`, decayed per step or per episode; subclasses give the update."""

    kind = ""
    config_class: type = type(None)       # the subclass's hyperparameter dataclass (its defaults when config is None)

    def __init__(self, obs_dim: int, act_dim: int, action_low, action_high, config=None, seed: int = 0):
        self.config = cfg = config or self.config_class()
        self.actions = DiscreteActions(act_dim, action_low, action_high, cfg.levels)
        self.exploration = EpsilonGreedy(cfg.epsilon, cfg.epsilon_decay, cfg.epsilon_min, cfg.epsilon_decay_per)
        self.epsilon = cfg.epsilon
        with seeded_init(seed):
            self.q = QValues(cfg.layout, obs_dim, self.actions.n, cfg.width, self.actions.codes)
        self.q_net = self.q.net
        self.optimizer = torch.optim.Adam(self.q_net.parameters(), lr=cfg.lr, weight_decay=cfg.l2, foreach=True)
        self.rng = np.random.default_rng(seed)
        self.updates = 0

    @torch.no_grad()
    def q_values(self, obs: np.ndarray) -> torch.Tensor:
        """Q(s, .) of one observation, (n_actions,)."""
        return self.q(self.q_net, torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))[0]

    def explore_index(self, obs: np.ndarray) -> int:
        """Eq. 16: a random action with probability epsilon, else argmax_a Q(s, a) (no decay: `act` decays)."""
        if self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.actions.n))
        return int(self.q_values(obs).argmax())

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        if deterministic:
            return self.actions.value(int(self.q_values(obs).argmax()))
        index = self.explore_index(obs)
        if self.exploration.per == "step":            # Eq. 17 after each exploring step
            self.epsilon = self.exploration.after(self.epsilon)
        return self.actions.value(index)

    def random_action(self, rng: np.random.Generator) -> np.ndarray:
        return self.actions.random(rng)

    def end_episode(self) -> None:
        if self.exploration.per == "episode":
            self.epsilon = self.exploration.after(self.epsilon)
