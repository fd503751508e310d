"""`CuGROPolicy`: acting from a checkpoint, told the task index (the continual-RL test setting).

    policy = CuGROPolicy.from_checkpoint("runs/cpu/task_03")
    action = policy.act(obs, task_index=1)             # raw observation -> action in the env's bounds
    actions = policy.act_batch(obs_batch, task_index=1)

Each decision is the SfBC selection of `cugro_ros.core.acting` (M candidates from the behavior model
in one batched pass, scored by critic head k, softmax(alpha Q) draw of `num_selected` without
replacement, averaged; `deterministic=True` takes the arg-max), with the acting sampler and steps of
the config (overridable, e.g. to compare few-step and 100-step sampling).
"""

from __future__ import annotations

import dataclasses
import os
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from cugro_ros.core.cugro.learner import CuGROLearner
from cugro_ros.core.finite import NonFiniteActionError, check_model_input
from cugro_ros.core.tasks import TaskSpec

if TYPE_CHECKING:
    from cugro_ros.core.cugro.config import CuGROConfig


class UnknownTaskError(ValueError):
    """The policy was asked to act on a task index it has not learned."""


class CuGROPolicy:
    def __init__(self, learner: CuGROLearner, seed: int = 0):
        if learner.behavior is None or learner.critic is None:
            raise ValueError("CuGROPolicy needs a learner that has learned at least one task")
        self.learner = learner
        self.generator = torch.Generator(device=learner.device).manual_seed(int(seed))
        self.stored_acting = learner.config.acting   # the checkpoint's own: overrides apply on top of it

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, seed: int = 0, device: str | None = None,
                        **acting: Any) -> CuGROPolicy:
        """Load a complete checkpoint; `acting` overrides acting settings (steps, solver, num_candidates...).

        `device` (default: the checkpoint's, or "cpu" where CUDA is not available) is where it acts.
        """
        from cugro_ros.core.cugro.checkpoint import read_manifest
        from cugro_ros.core.cugro.config import CuGROConfig

        stored = read_manifest(path)["config"]
        if device is None:
            device = stored.get("device", "cpu")
            if device.startswith("cuda") and not torch.cuda.is_available():
                device = "cpu"
        config = CuGROConfig.from_record({**stored, "device": device}, f"{path}/manifest.json config")
        learner, progress = CuGROLearner.from_checkpoint(path, config=config, load_state_model=False)
        if progress is not None:
            raise ValueError(f"checkpoint {path} is a phase checkpoint of an unfinished task; "
                             "act from a complete task_NN/ checkpoint")
        policy = cls(learner, seed)
        if acting:
            policy.set_acting(**acting)
        return policy

    def acting_config(self, **acting: Any) -> CuGROConfig:
        """The learner's config acting with `acting` (steps, num_candidates, ...; None: the checkpoint's own)
        on top of the checkpoint's acting settings, not of earlier overrides; validated (ConfigError)."""
        settings = {**dataclasses.asdict(self.stored_acting), **{k: v for k, v in acting.items() if v is not None}}
        return self.learner.config.replace(**{f"acting.{k}": v for k, v in settings.items()})

    def set_acting(self, **acting: Any) -> None:
        """Act with `acting` from now on; a setting left out or None goes back to the checkpoint's."""
        self.learner.config = self.acting_config(**acting)

    def reseed(self, seed: int, task: int = 0) -> None:
        """Seed the acting draws for `task`: seed + 7919 k (a prime stride, so that the tasks' draws
        differ); `cugro evaluate` and the policy node both reseed this way, the same numbers follow."""
        self.generator.manual_seed(int(seed) + 7919 * int(task))

    @property
    def acting(self):
        return self.learner.config.acting

    @property
    def num_tasks(self) -> int:
        return self.learner.critic.num_heads

    @property
    def tasks(self) -> list[TaskSpec]:
        return [r.spec for r in self.learner.records[:self.num_tasks]]

    @property
    def state_dim(self) -> int:
        return self.learner.state_dim

    @property
    def action_dim(self) -> int:
        return self.learner.action_dim

    def task_info(self, task_index: int) -> dict[str, Any]:
        self._check(task_index)
        r = self.learner.records[task_index]
        return {"spec": r.spec, "behavior_return": r.behavior_return, "random_return": r.random_return}

    def _check(self, task_index: int) -> None:
        if isinstance(task_index, bool) or not isinstance(task_index, (int, np.integer)) \
                or not 0 <= task_index < self.num_tasks:
            raise UnknownTaskError(f"task index {task_index!r} has not been learned by this policy "
                                   f"(it knows tasks 0..{self.num_tasks - 1})")

    def act_batch(self, obs: np.ndarray, task_index: int, deterministic: bool = False) -> np.ndarray:
        """(B, state_dim) raw observations -> (B, action_dim) actions, clipped to the env's bounds."""
        self._check(task_index)
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.state_dim:
            raise ValueError(f"act_batch: observations must be (B, {self.state_dim}), got {obs.shape}")
        check_model_input(obs)
        with np.errstate(over="ignore", invalid="ignore"):   # an overflow is caught just below, not warned
            actions = self.learner.act_batch(obs, int(task_index), deterministic, self.generator)
        if not np.all(np.isfinite(actions)):
            # e.g. a finite input whose normalised value overflows float32 inside the networks.
            raise NonFiniteActionError("the decision is not finite (NaN/inf): an input the networks overflow on")
        return actions

    def act(self, obs: np.ndarray, task_index: int, deterministic: bool = False) -> np.ndarray:
        """One raw observation (state_dim,) -> one action (action_dim,)."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 1:
            raise ValueError(f"act: observation must be 1-D ({self.state_dim},), got {obs.shape}; use act_batch")
        return self.act_batch(obs[None], task_index, deterministic)[0]

    def describe(self) -> dict[str, Any]:
        return {"method": self.learner.method.name, "tasks": [t.to_dict() for t in self.tasks],
                "acting": dataclasses.asdict(self.acting)}
