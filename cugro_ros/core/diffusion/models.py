"""The two generative models of CuGRO, built on the diffusion pieces (schedule, network, loss, sampler).

- `BehaviorModel`: mu_phi(a | s), a diffusion over actions conditioned on the state (not on the task, as
  in the paper); with `num_task_slots > 0` it is mu_phi(a | s, k), conditioned on the state and a one-hot
  task vector (the `behavior.task_conditioned` option, docs/learner.md).
- `StateModel`: p_varphi(s | k), a diffusion over states conditioned on a one-hot task vector of a fixed
  size `num_task_slots` (the maximum number of tasks), so the condition size never changes as tasks
  arrive and a model can be initialised from the previous task's weights.

Both live in the per-task min-max normalised space [-1, 1]; normalisation is the caller's job
(`cugro_ros.core.normalize.MinMaxNormalizer`). Both are `nn.Module`s: their state_dict holds the
network (incl. the fixed Fourier features) and nothing else, so they save and load with safetensors.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cugro_ros.core.diffusion.loss import NoiseTarget, noise_prediction_loss
from cugro_ros.core.diffusion.networks import DenseUNet, DenseUNetConfig
from cugro_ros.core.diffusion.samplers import DEFAULT_SOLVER, DEFAULT_STEPS, Solver, sample
from cugro_ros.core.diffusion.schedule import VPSchedule

NetConfig = DenseUNetConfig | Mapping[str, Any] | None


def _make_net(data_dim: int, cond_dim: int, net_config: NetConfig) -> DenseUNet:
    cfg = DenseUNetConfig.from_any(net_config)
    return DenseUNet(data_dim, cond_dim, cfg.widths, cfg.embed_dim, cfg.fourier_scale, cfg.fourier_features)


def task_condition(states: Tensor, task_ids: Tensor | int | None, num_task_slots: int, who: str) -> Tensor:
    """A behaviour model's condition: the states (N, state_dim), or [states, one_hot(k)] when it has task
    slots; ValueError when task ids are missing for a task-conditioned model or given to one that is not."""
    if num_task_slots == 0:
        if task_ids is not None:
            raise ValueError(f"{who}: task ids given to a model that is not task-conditioned")
        return states
    if task_ids is None:
        raise ValueError(f"{who}: this model is task-conditioned (mu(a | s, k)): pass task_ids")
    return torch.cat([states, one_hot_tasks(task_ids, num_task_slots, states.shape[0], states, who)], dim=1)


def one_hot_tasks(task_ids: Tensor | int, num_task_slots: int, n: int, like: Tensor, who: str) -> Tensor:
    """One-hot task vectors (n, num_task_slots) for task indices (n,) or one int (repeated n times)."""
    ids = torch.as_tensor(task_ids, dtype=torch.long, device=like.device).reshape(-1)
    if ids.numel() == 1 and n != 1:
        ids = ids.expand(n)
    if ids.numel() != n:
        raise ValueError(f"{who}: {n} rows but {ids.numel()} task ids")
    if n and (int(ids.min()) < 0 or int(ids.max()) >= num_task_slots):
        raise ValueError(f"{who}: task ids must be in [0, {num_task_slots}), got [{int(ids.min())}, "
                         f"{int(ids.max())}] (raise num_task_slots for more tasks)")
    return F.one_hot(ids, num_task_slots).to(like.dtype)


class BehaviorModel(nn.Module):
    """mu_phi(a | s): actions (N, action_dim) given normalised states (N, state_dim).

    `num_task_slots > 0` makes it mu_phi(a | s, k): the network's condition is [s, one_hot(k)], and
    `loss` / `sample` need the task ids.
    """

    def __init__(self, state_dim: int, action_dim: int, net_config: NetConfig = None,
                 schedule: VPSchedule | None = None, num_task_slots: int = 0) -> None:
        super().__init__()
        if num_task_slots < 0:
            raise ValueError(f"BehaviorModel: num_task_slots must be >= 0, got {num_task_slots}")
        self.state_dim, self.action_dim = int(state_dim), int(action_dim)
        self.num_task_slots = int(num_task_slots)
        self.schedule = schedule or VPSchedule()
        self.net = _make_net(self.action_dim, self.state_dim + self.num_task_slots, net_config)

    @property
    def task_conditioned(self) -> bool:
        return self.num_task_slots > 0

    def condition(self, states: Tensor, task_ids: Tensor | int | None) -> Tensor:
        """The network's condition for normalised states (N, state_dim): the states, or [states, one_hot(k)]."""
        return task_condition(states, task_ids, self.num_task_slots, "BehaviorModel")

    def _check(self, name: str, x: Tensor, dim: int) -> None:
        if x.ndim != 2 or x.shape[1] != dim:
            raise ValueError(f"BehaviorModel: {name} must be (N, {dim}), got {tuple(x.shape)}")

    def loss(self, states: Tensor, actions: Tensor, task_ids: Tensor | None = None,
             generator: torch.Generator | None = None, shard: tuple[int, int] = (0, 1),
             target: NoiseTarget | None = None, condition_dropout: float = 0.0) -> Tensor:
        """DSM loss on this batch; `shard` = (rank, world_size) of a data-parallel global batch, `target` a
        replacement of the regression target (see loss.py), `condition_dropout` the fraction of rows whose task
        one-hot is zeroed (task-conditioned models only; ours)."""
        self._check("states", states, self.state_dim)
        self._check("actions", actions, self.action_dim)
        if states.shape[0] != actions.shape[0]:
            raise ValueError(f"BehaviorModel.loss: {states.shape[0]} states but {actions.shape[0]} actions")
        cond = self.condition(states, task_ids)
        if condition_dropout > 0 and self.task_conditioned:
            # drawn for the whole global batch, like t and z, so every rank drops the rows one process would
            n, (rank, world) = cond.shape[0], shard
            drop = torch.rand(n * world, generator=generator, device=cond.device)[rank * n:(rank + 1) * n]
            cond = cond.clone()
            cond[drop < condition_dropout, self.state_dim:] = 0
        return noise_prediction_loss(self.net, self.schedule, actions, cond, generator, shard, target)

    def sample(self, states: Tensor, steps: int = DEFAULT_STEPS, solver: str | Solver = DEFAULT_SOLVER,
               generator: torch.Generator | None = None, num_per_state: int = 1, clip: bool = True,
               task_ids: Tensor | int | None = None, shared_per_state: int = 0) -> Tensor:
        """`num_per_state` actions per state, (B * num_per_state, action_dim); rows i*M .. i*M+M-1 belong to
        state i. All candidates are solved together: one network call per solver step. `task_ids`: one per
        state, or one int for all (task-conditioned models only). `shared_per_state` (ours): the last this many
        of each state's candidates are drawn with the task one-hot zeroed, from the shared mu(a | s) that a
        model trained with condition dropout has learned over every task's rows."""
        if states.ndim == 1:
            states = states[None]
        self._check("states", states, self.state_dim)
        if num_per_state < 1:
            raise ValueError(f"BehaviorModel.sample: num_per_state must be >= 1, got {num_per_state}")
        if not 0 <= shared_per_state <= num_per_state:
            raise ValueError(f"BehaviorModel.sample: shared_per_state must be in [0, num_per_state={num_per_state}], "
                             f"got {shared_per_state}")
        if shared_per_state and not self.task_conditioned:
            raise ValueError("BehaviorModel.sample: shared_per_state needs a task-conditioned model (mu(a | s, k))")
        n = states.shape[0] * num_per_state
        cond = self.condition(states, task_ids)
        if shared_per_state == num_per_state:
            cond = cond.clone()                                        # every candidate shared: one row per state
            cond[:, self.state_dim:] = 0
        elif shared_per_state:
            cond = cond.repeat_interleave(num_per_state, dim=0)        # one row per candidate
            shared = torch.arange(n, device=cond.device) % num_per_state >= num_per_state - shared_per_state
            cond[shared, self.state_dim:] = 0
        return sample(self.net, self.schedule, cond, n, self.action_dim, solver, steps, generator, clip)


class StateModel(nn.Module):
    """p_varphi(s | k): normalised states (N, state_dim) given the task index k in [0, num_task_slots)."""

    def __init__(self, state_dim: int, num_task_slots: int, net_config: NetConfig = None,
                 schedule: VPSchedule | None = None) -> None:
        super().__init__()
        if num_task_slots < 1:
            raise ValueError(f"StateModel: num_task_slots must be >= 1, got {num_task_slots}")
        self.state_dim, self.num_task_slots = int(state_dim), int(num_task_slots)
        self.schedule = schedule or VPSchedule()
        self.net = _make_net(self.state_dim, self.num_task_slots, net_config)

    def task_condition(self, task_ids: Tensor | int) -> Tensor:
        """One-hot task vectors (N, num_task_slots) for task indices (N,) or a single int."""
        ids = torch.as_tensor(task_ids).reshape(-1)
        return one_hot_tasks(ids, self.num_task_slots, ids.numel(), self.net.out.weight, "StateModel")

    def loss(self, states: Tensor, task_ids: Tensor, generator: torch.Generator | None = None,
             shard: tuple[int, int] = (0, 1), target: NoiseTarget | None = None) -> Tensor:
        """DSM loss on this batch; `shard` = (rank, world_size) of a data-parallel global batch, `target` a
        replacement of the regression target (see loss.py)."""
        if states.ndim != 2 or states.shape[1] != self.state_dim:
            raise ValueError(f"StateModel: states must be (N, {self.state_dim}), got {tuple(states.shape)}")
        cond = self.task_condition(task_ids)
        if cond.shape[0] != states.shape[0]:
            raise ValueError(f"StateModel.loss: {states.shape[0]} states but {cond.shape[0]} task ids")
        return noise_prediction_loss(self.net, self.schedule, states, cond, generator, shard, target)

    def sample(self, task_id: int, n: int, steps: int = 100, solver: str | Solver = "dpm_solver_3",
               generator: torch.Generator | None = None, clip: bool = True) -> Tensor:
        """n states of task `task_id`, (n, state_dim), one network call per solver step for all n."""
        return sample(self.net, self.schedule, self.task_condition(int(task_id)), n, self.state_dim, solver,
                      steps, generator, clip)
