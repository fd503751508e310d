"""Deep Q-Network (Mnih et al. 2015) as the thesis runs it (seed 002, Sec. 2.2.1, Algorithm 1).

A critic Q(S, A; phi) and a target critic of the same structure; epsilon-greedy acting (Eqs. 16-17);
every step a uniform minibatch of M transitions from the replay memory and the loss of Eq. 27:

    L(phi) = 1 / (2 M) sum_i (R_i + gamma max_A' Q_target(S'_i, A'; phi_target) - Q(S_i, A_i; phi))^2

The target is updated every `target_update_every` updates as phi_target <- tau phi + (1 - tau)
phi_target ("a proportion tau of the parameters"); tau = 1 is a hard copy. Defaults: Tables 7 and 9
(critic 2 with 32 neurons per layer, NN2.4; learning rate 1e-3, exploration 50 % decaying by 1e-4
down to 0.001, minibatch 64, discount 0.99, L2 factor 0.005). The thesis does not give the target
update: tau = 1e-3 every update is MATLAB's default, which it ran.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch

from cugro_ros.core.agents.networks import soft_update
from cugro_ros.core.agents.replay import Batch
from cugro_ros.core.pump_turbine.agents.value_based import EpsilonGreedy, ValueBasedAgent


@dataclass(frozen=True)
class DQNConfig:
    layout: str = "q2"               # q1: Q(s, a) one output (Fig. 9); q2: one output per action (Fig. 10)
    width: int = 32                  # N (q1: N_c2, Table 3) or N_c (q2, Table 4); NN2.4
    lr: float = 1e-3                 # Table 9
    epsilon: float = 0.5             # Table 9
    epsilon_decay: float = 1e-4      # Table 9
    epsilon_min: float = 0.001       # Table 7
    epsilon_decay_per: str = "step"  # step (MATLAB) | episode (the thesis's Eq. 17 text)
    batch_size: int = 64             # Table 7
    gamma: float = 0.99              # Table 7
    l2: float = 0.005                # Table 7: regularisation factor
    tau: float = 1e-3                # target smoothing (MATLAB default)
    target_update_every: int = 1     # updates between target updates (MATLAB default)
    levels: tuple[float, ...] | None = None   # action values; None: the Box's two ends / Discrete's indices

    def __post_init__(self) -> None:
        if self.levels is not None:
            object.__setattr__(self, "levels", tuple(float(v) for v in self.levels))
        if not (self.width >= 1 and self.lr > 0 and self.batch_size >= 1 and 0 <= self.gamma <= 1
                and self.l2 >= 0 and 0 < self.tau <= 1 and self.target_update_every >= 1):
            raise ValueError(f"dqn: width, batch_size, target_update_every >= 1, lr > 0, gamma in [0, 1], "
                             f"l2 >= 0, tau in (0, 1] needed, got {self}")
        EpsilonGreedy(self.epsilon, self.epsilon_decay, self.epsilon_min, self.epsilon_decay_per)


class DQN(ValueBasedAgent):
    kind = "dqn"
    config_class = DQNConfig

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.target_net = copy.deepcopy(self.q_net)

    def update(self, batch: Batch) -> dict[str, float]:
        cfg = self.config
        with torch.no_grad():   # y_i = R_i + gamma max_A' Q_target(S'_i, A')   (no bootstrap at termination)
            q_next = self.q(self.target_net, batch.next_obs).max(dim=1, keepdim=True).values
            target = batch.rewards + cfg.gamma * (1.0 - batch.terminated) * q_next
        index = self.actions.indices(batch.actions)
        q = self.q(self.q_net, batch.obs).gather(1, index[:, None])
        loss = 0.5 * ((target - q) ** 2).mean()                                   # Eq. 27
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.updates += 1
        if self.updates % cfg.target_update_every == 0:
            soft_update(self.target_net, self.q_net, cfg.tau)
        return {"q_loss": loss.item(), "q": q.mean().item(), "epsilon": self.epsilon}
