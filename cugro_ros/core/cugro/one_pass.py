"""A one-pass behaviour model beside the diffusion one: GAC's generative actor (seed 001) in CuGRO acting.

Ours, not the CuGRO paper's: an implicit quantile network G(s[, k], tau), tau ~ U[0, 1]^A (the GAC
reproduction's `IQNActor`), is fitted in the behaviour phase on the very rows the diffusion behaviour
model learns from (task K's real pairs and the replayed pseudo pairs of the old tasks, in the policy
frame), by the Huber quantile loss of the report (Eqs. 4-5):

    L = E_{(s, a), tau} sum_j |tau_j - 1{a_j < G_j(s, tau)}| Huber_kappa(a_j - G_j(s, tau)) / kappa

So G_j(s, tau_j) is the tau_j-quantile of action dimension j given s: drawing tau uniformly samples each
dimension's marginal (IQN, not AIQN: the dimensions are drawn independently). With `acting.candidates:
iqn` the M candidates of an SfBC decision come from one forward pass of G instead of the ODE solver;
the critic and the choice are unchanged. `sample` has `BehaviorModel.sample`'s signature, so
`core.acting.select_actions` takes either model.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from cugro_ros.core.agents.quantile import IQNActor, huber_quantile_loss
from cugro_ros.core.diffusion.models import task_condition


class OnePassBehavior(nn.Module):
    def __init__(self, state_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256), features: int = 64,
                 num_task_slots: int = 0, kappa: float = 0.1):
        super().__init__()
        if num_task_slots < 0 or kappa <= 0:
            raise ValueError(f"OnePassBehavior: num_task_slots >= 0 and kappa > 0 needed, got {num_task_slots}, "
                             f"{kappa}")
        self.state_dim, self.action_dim = int(state_dim), int(action_dim)
        self.num_task_slots, self.kappa = int(num_task_slots), float(kappa)
        self.actor = IQNActor(self.state_dim + self.num_task_slots, self.action_dim, tuple(hidden), features)

    @property
    def task_conditioned(self) -> bool:
        return self.num_task_slots > 0

    def condition(self, states: Tensor, task_ids: Tensor | int | None) -> Tensor:
        return task_condition(states, task_ids, self.num_task_slots, "OnePassBehavior")

    def loss(self, states: Tensor, actions: Tensor, task_ids: Tensor | None = None,
             generator: torch.Generator | None = None, shard: tuple[int, int] = (0, 1)) -> Tensor:
        """The Huber quantile loss of one batch, one tau per row (drawn from `generator` on this rank)."""
        if states.ndim != 2 or actions.ndim != 2 or states.shape[0] != actions.shape[0] \
                or states.shape[1] != self.state_dim or actions.shape[1] != self.action_dim:
            raise ValueError(f"OnePassBehavior.loss: states (N, {self.state_dim}) and actions (N, {self.action_dim}) "
                             f"expected, got {tuple(states.shape)}, {tuple(actions.shape)}")
        tau = torch.rand(actions.shape, generator=generator, device=actions.device)
        prediction = self.actor(self.condition(states, task_ids), tau)
        # tanh keeps G in (-1, 1); the policy frame's bounds map the data to [-1, 1] exactly
        return huber_quantile_loss(actions.clamp(-1.0, 1.0), prediction, tau, self.kappa).sum(dim=1).mean()

    @torch.no_grad()
    def sample(self, states: Tensor, steps: int | None = None, solver: object = None,
               generator: torch.Generator | None = None, num_per_state: int = 1, clip: bool = True,
               task_ids: Tensor | int | None = None) -> Tensor:
        """`num_per_state` actions per state in one forward pass, (B * num_per_state, action_dim), rows
        i*M .. i*M+M-1 for state i (as `BehaviorModel.sample`; `steps` and `solver` do not apply)."""
        if num_per_state < 1:
            raise ValueError(f"OnePassBehavior.sample: num_per_state must be >= 1, got {num_per_state}")
        cond = self.condition(states, task_ids)
        n = cond.shape[0] * num_per_state
        tau = torch.rand(n, self.action_dim, generator=generator, device=states.device)
        return self.actor(cond.repeat_interleave(num_per_state, dim=0), tau)
