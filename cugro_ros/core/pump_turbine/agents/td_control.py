"""Q-learning and SARSA with a neural critic (seed 002, Sec. 2.2.1, Eqs. 24-26): online, one
transition per update, no replay memory and no target network.

    Q-learning  Delta = R + gamma max_A Q(S', A) - Q(S, A)          (Eq. 24, off-policy)
    SARSA       Delta = R + gamma Q(S', A') - Q(S, A),  A' ~ eps-greedy(S')   (Eq. 26, on-policy)
    phi <- phi - alpha grad_phi (1/2) Delta^2                       (Eq. 25, the semi-gradient: the
                                                                     target is not differentiated)

Both are driven through `learn(transition)` (AgentLoop calls it instead of sampling a minibatch).
SARSA needs A', the action actually taken in S': it holds each transition back until the next one
of the same episode arrives and reads A' from it; at the end of an episode it bootstraps from
A' ~ eps-greedy(S') after a truncation and from nothing after a termination. The update uses Adam
(what MATLAB's toolbox, which the thesis ran, uses for the critic) with Table 7's L2 factor.
Defaults: Table 17 where legible (critic 2 with 32 neurons, learning rate 1e-4; exploration 50 %
for Q, 1 % for SARSA, decay 1e-4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cugro_ros.core.pump_turbine.agents.value_based import EpsilonGreedy, ValueBasedAgent
from cugro_ros.core.simulation import Transition


@dataclass(frozen=True)
class TDControlConfig:
    layout: str = "q2"
    width: int = 32
    lr: float = 1e-4
    epsilon: float = 0.5
    epsilon_decay: float = 1e-4
    epsilon_min: float = 0.001
    epsilon_decay_per: str = "step"
    gamma: float = 0.99
    l2: float = 0.005
    batch_size: int = 1              # the loop's minibatch size; these agents learn from each transition
    levels: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.levels is not None:
            object.__setattr__(self, "levels", tuple(float(v) for v in self.levels))
        if not (self.width >= 1 and self.lr > 0 and 0 <= self.gamma <= 1 and self.l2 >= 0 and self.batch_size >= 1):
            raise ValueError(f"{type(self).__name__}: width, batch_size >= 1, lr > 0, gamma in [0, 1], l2 >= 0 "
                             f"needed, got {self}")
        EpsilonGreedy(self.epsilon, self.epsilon_decay, self.epsilon_min, self.epsilon_decay_per)


@dataclass(frozen=True)
class QLearningConfig(TDControlConfig):
    pass


@dataclass(frozen=True)
class SARSAConfig(TDControlConfig):
    epsilon: float = 0.01            # Table 17


class _TDControl(ValueBasedAgent):
    def td_step(self, t: Transition, bootstrap: float) -> dict[str, float]:
        """Eq. 25 for one transition with target R + gamma * bootstrap."""
        obs = torch.as_tensor(t.obs, dtype=torch.float32).reshape(1, -1)
        index = self.actions.indices(torch.as_tensor(t.action, dtype=torch.float32).reshape(1, -1))
        q = self.q(self.q_net, obs)[0, index[0]]
        delta = float(t.reward) + self.config.gamma * bootstrap - q
        loss = 0.5 * delta ** 2
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.updates += 1
        return {"q_loss": loss.item(), "q": q.item(), "epsilon": self.epsilon}

    def update(self, batch) -> dict[str, float]:
        raise TypeError(f"{self.kind} learns online from each transition (learn), not from minibatches")


class QLearning(_TDControl):
    kind = "q_learning"
    config_class = QLearningConfig

    def learn(self, t: Transition) -> dict[str, float]:
        bootstrap = 0.0 if t.terminated else float(self.q_values(t.next_obs).max())   # max_A Q(S', A)
        return self.td_step(t, bootstrap)


class SARSA(_TDControl):
    kind = "sarsa"
    config_class = SARSAConfig

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.pending: Transition | None = None   # the transition waiting for its A'

    def learn(self, t: Transition) -> dict[str, float] | None:
        info = None
        if self.pending is not None:
            p = self.pending
            if p.episode == t.episode and np.array_equal(np.asarray(p.next_obs), np.asarray(t.obs)):
                # A' is the action the agent took in S' (this transition's)
                a_next = self.actions.indices(torch.as_tensor(t.action, dtype=torch.float32).reshape(1, -1))[0]
                info = self.td_step(p, float(self.q_values(p.next_obs)[a_next]))
            else:   # the stream broke (a new episode began without the old one's end): no A' to use
                info = self.finish(p)
        self.pending = None
        if t.done:
            return self.finish(t) or info
        self.pending = t
        return info

    def finish(self, t: Transition) -> dict[str, float]:
        if t.terminated:
            return self.td_step(t, 0.0)
        return self.td_step(t, float(self.q_values(t.next_obs)[self.explore_index(t.next_obs)]))
