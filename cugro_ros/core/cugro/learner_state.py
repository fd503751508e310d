"""`LearnerState`: what a CuGRO learner holds (its config and method, the per-task records and the policy
frame, the three models and the one-pass model) and how it computes (device, precision, seeded generators,
tensors). The learner (learner.py) runs Algorithm 1 on it; the phases the learner calls read and fill it:
the replay phase (replay.py) and the checkpoints (learner_checkpoint.py)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

from cugro_ros.core.cugro.config import CuGROConfig
from cugro_ros.core.cugro.critic import MultiHeadCritic
from cugro_ros.core.cugro.distributed import DistContext, check_batches
from cugro_ros.core.cugro.errors import LearnerError
from cugro_ros.core.cugro.methods import Method, get_method
from cugro_ros.core.cugro.one_pass import OnePassBehavior
from cugro_ros.core.cugro.records import PolicyFrame, TaskRecord, phase_seed
from cugro_ros.core.cugro.returns import episode_cuts, monte_carlo_returns
from cugro_ros.core.data import Dataset
from cugro_ros.core.diffusion.models import BehaviorModel, StateModel
from cugro_ros.core.diffusion.schedule import VPSchedule
from cugro_ros.core.precision import PrecisionError, check_precision, compute_precision
from cugro_ros.core.progress import ProgressLog


def to_numpy(x: torch.Tensor) -> np.ndarray:
    return x.detach().double().cpu().numpy()   # also from a bf16 tensor (numpy has no bf16)


class LearnerState:
    """The models, the per-task records and the frame of one run of a method, and how they compute."""

    def __init__(self, config: CuGROConfig, method: Method | str, log: ProgressLog | None = None):
        self.method = get_method(method) if isinstance(method, str) else method
        self.config = config = self.method.configure(config)
        self.log = log or ProgressLog(enabled=False)
        self.records: list[TaskRecord] = []
        self.frame = PolicyFrame(config.normalization.policy_frame, self.records)
        self.state_dim: int | None = None
        self.action_dim: int | None = None
        self.behavior: BehaviorModel | None = None
        self.state_model: StateModel | None = None
        self.critic: MultiHeadCritic | None = None
        self.one_pass: OnePassBehavior | None = None   # `one_pass.enabled` (ours): IQN candidates for acting
        self.state_model_tasks = 0        # tasks the state model has been trained on
        self.history: list[dict[str, Any]] = []   # per learned task: position, spec, per-phase stats
        self.device = torch.device(config.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise LearnerError(f"config device '{config.device}' but CUDA is not available here")
        if config.torch_threads > 0:
            torch.set_num_threads(config.torch_threads)
        for name, value in dataclasses.asdict(config.precision).items():
            try:
                check_precision(value, self.device, f"precision.{name}")
            except PrecisionError as exc:
                raise LearnerError(str(exc)) from None
        self.dist = DistContext.current()    # this rank under torchrun; world size 1 otherwise
        check_batches(config, self.dist.world_size)

    @property
    def num_tasks(self) -> int:
        """Tasks registered (the last one may still be in progress)."""
        return len(self.records)

    def _precision(self, phase: str):
        """The compute-precision context of `phase` (a field of config.precision)."""
        return compute_precision(getattr(self.config.precision, phase), self.device)

    def _tensor(self, x: np.ndarray, dtype=np.float32) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x, dtype=dtype)).to(self.device)

    def _generator(self, position: int, phase: str) -> torch.Generator:
        return torch.Generator(device=self.device).manual_seed(phase_seed(self.config.seed, position, phase) ^ 0x5EED)

    def _behavior_task(self, task: int) -> int | None:
        """The behavior model's condition when sampling for one task: `task` if it is task-conditioned."""
        return int(task) if self.behavior.task_conditioned else None

    def mc_targets(self, dataset: Dataset, task: int) -> np.ndarray:
        """Task `task`'s normalised Monte-Carlo targets G_tilde for every row of `dataset`."""
        g = monte_carlo_returns(dataset.rewards, episode_cuts(dataset.terminated, dataset.truncated, dataset.episode),
                                self.config.critic.gamma)
        return self.records[task].returns.normalize(g)

    # -- models ---------------------------------------------------------------------------------
    def _schedule(self) -> VPSchedule:
        return VPSchedule(self.config.diffusion.beta_min, self.config.diffusion.beta_max)

    def _build_models(self, state_dim: int, action_dim: int, with_state_model: bool) -> None:
        c = self.config
        self.state_dim, self.action_dim = state_dim, action_dim
        self.behavior = BehaviorModel(state_dim, action_dim, c.behavior.net.to_net_config(), self._schedule(),
                                      num_task_slots=c.max_tasks if c.behavior.task_conditioned else 0)
        self.state_model = (StateModel(state_dim, c.max_tasks, c.state.net.to_net_config(), self._schedule())
                            if with_state_model else None)
        self.critic = MultiHeadCritic(state_dim, action_dim, c.critic.hidden_dim, c.critic.num_layers, c.max_tasks)
        o = c.one_pass
        self.one_pass = (OnePassBehavior(state_dim, action_dim, tuple(o.hidden), o.features,
                                         c.max_tasks if c.behavior.task_conditioned else 0, o.kappa)
                         if o.enabled else None)
        for model in (self.behavior, self.state_model, self.critic, self.one_pass):
            if model is not None:
                model.to(self.device)
