"""The learner's checkpoint side, called by the learner (learner.py) on its state: what it writes (its
manifest, weights and the replay of a task in progress) and how a learner is rebuilt from a checkpoint
directory. The file format itself is core/cugro/checkpoint.py."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import torch

from cugro_ros.core.cugro.checkpoint import CheckpointError, load_into, read_arrays, read_manifest, read_weights
from cugro_ros.core.cugro.config import CuGROConfig
from cugro_ros.core.cugro.learner_state import LearnerState
from cugro_ros.core.cugro.records import PolicyFrame, TaskProgress, TaskRecord
from cugro_ros.core.precision import resolve_precision
from cugro_ros.core.progress import ProgressLog
from cugro_ros.core.version import __version__

Learner = TypeVar("Learner", bound=LearnerState)


def manifest(learner: LearnerState, progress: TaskProgress | None = None) -> dict[str, Any]:
    complete = progress is None or progress.complete
    return {
        "kind": "complete" if complete else "partial",
        "method": learner.method.name,
        "config": learner.config.to_dict(),
        # What each phase computed in (`auto` resolved on this device); the weights are fp32 whatever
        # it says, so the checkpoint loads and acts at any precision.
        "precision": {name: resolve_precision(value, learner.device)
                      for name, value in dataclasses.asdict(learner.config.precision).items()},
        "dims": {"state_dim": learner.state_dim, "action_dim": learner.action_dim},
        "tasks": [r.to_dict() for r in learner.records],
        "frame": learner.frame.to_dict(),
        "state_model_tasks": learner.state_model_tasks,
        "critic_heads": learner.critic.num_heads if learner.critic else 0,
        "history": learner.history,
        "progress": None if complete else progress.to_dict(),
        "cugro_ros_version": __version__,
    }


def weights(learner: LearnerState) -> dict[str, dict[str, torch.Tensor]]:
    out = {}
    if learner.behavior is not None:
        out["behavior"] = learner.behavior.state_dict()
        out["critic"] = learner.critic.state_dict()
    if learner.state_model is not None:
        out["state"] = learner.state_model.state_dict()
    if learner.one_pass is not None:
        out["one_pass"] = learner.one_pass.state_dict()
    return out


def replay_arrays(progress: TaskProgress | None) -> dict[str, np.ndarray] | None:
    return progress.replay if progress is not None and not progress.complete and progress.replay else None


def restore(make_learner: Callable[[CuGROConfig, str, ProgressLog | None], Learner], path,
            log: ProgressLog | None = None, config: CuGROConfig | None = None,
            load_state_model: bool = True) -> tuple[Learner, TaskProgress | None]:
    """Rebuild the learner `make_learner(config, method, log)` (and the in-progress task, for a phase
    checkpoint) from a directory.

    `config` replaces the stored config (the caller checks that it is compatible); acting needs no
    state model (`load_state_model=False`).
    """
    stored_manifest = read_manifest(path)
    try:
        stored = CuGROConfig.from_record(stored_manifest["config"], f"{path}/manifest.json config")
        learner = make_learner(config or stored, stored_manifest["method"], log)
        learner.records.extend(TaskRecord.from_dict(t) for t in stored_manifest["tasks"])
        learner.frame = PolicyFrame.from_dict(stored_manifest["frame"], learner.records)
        learner.state_model_tasks = int(stored_manifest["state_model_tasks"])
        learner.history = list(stored_manifest["history"])
        dims = stored_manifest["dims"]
        heads = int(stored_manifest["critic_heads"])
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, CheckpointError):
            raise
        raise CheckpointError(f"checkpoint {path}/manifest.json: malformed: {exc!r}") from exc
    if dims["state_dim"] is not None:
        with_state = load_state_model and "state" in stored_manifest["files"]
        learner._build_models(int(dims["state_dim"]), int(dims["action_dim"]), with_state)
        learner.critic.ensure_heads(heads)
        learner.critic.to(learner.device)
        load_into(learner.behavior, read_weights(path, stored_manifest, "behavior"), f"{path}/behavior.pt")
        load_into(learner.critic, read_weights(path, stored_manifest, "critic"), f"{path}/critic.pt")
        if learner.state_model is not None:
            load_into(learner.state_model, read_weights(path, stored_manifest, "state"), f"{path}/state.pt")
        if learner.one_pass is not None:
            load_into(learner.one_pass, read_weights(path, stored_manifest, "one_pass"), f"{path}/one_pass.pt")
        for model in (learner.behavior, learner.critic, learner.state_model, learner.one_pass):
            if model is not None:
                model.eval()
    progress = None
    if stored_manifest.get("kind") == "partial":
        progress = TaskProgress.from_dict(stored_manifest["progress"], read_arrays(path, stored_manifest))
    return learner, progress
