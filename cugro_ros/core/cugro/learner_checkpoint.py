"""The learner's checkpoint side: what `CuGROLearner` writes (its manifest, weights and the replay of a
task in progress) and how it is rebuilt from a checkpoint directory. A mixin of `CuGROLearner`, so the
learner module holds the algorithm only; the file format itself is core/cugro/checkpoint.py."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from cugro_ros import __version__
from cugro_ros.core.cugro.checkpoint import CheckpointError, load_into, read_arrays, read_manifest, read_weights
from cugro_ros.core.cugro.config import CuGROConfig
from cugro_ros.core.cugro.records import PolicyFrame, TaskProgress, TaskRecord
from cugro_ros.core.precision import resolve_precision
from cugro_ros.core.progress import ProgressLog

if TYPE_CHECKING:
    from cugro_ros.core.cugro.learner import CuGROLearner


class LearnerCheckpoint:
    """Checkpoint methods of `CuGROLearner` (its attributes: config, method, records, frame, models...)."""

    def manifest(self, progress: TaskProgress | None = None) -> dict[str, Any]:
        complete = progress is None or progress.complete
        return {
            "kind": "complete" if complete else "partial",
            "method": self.method.name,
            "config": self.config.to_dict(),
            # What each phase computed in (`auto` resolved on this device); the weights are fp32 whatever
            # it says, so the checkpoint loads and acts at any precision.
            "precision": {name: resolve_precision(value, self.device)
                          for name, value in dataclasses.asdict(self.config.precision).items()},
            "dims": {"state_dim": self.state_dim, "action_dim": self.action_dim},
            "tasks": [r.to_dict() for r in self.records],
            "frame": self.frame.to_dict(),
            "state_model_tasks": self.state_model_tasks,
            "critic_heads": self.critic.num_heads if self.critic else 0,
            "history": self.history,
            "progress": None if complete else progress.to_dict(),
            "cugro_ros_version": __version__,
        }

    def weights(self) -> dict[str, dict[str, torch.Tensor]]:
        out = {}
        if self.behavior is not None:
            out["behavior"] = self.behavior.state_dict()
            out["critic"] = self.critic.state_dict()
        if self.state_model is not None:
            out["state"] = self.state_model.state_dict()
        if self.one_pass is not None:
            out["one_pass"] = self.one_pass.state_dict()
        return out

    def replay_arrays(self, progress: TaskProgress | None) -> dict[str, np.ndarray] | None:
        return progress.replay if progress is not None and not progress.complete and progress.replay else None

    @classmethod
    def from_checkpoint(cls, path, log: ProgressLog | None = None, config: CuGROConfig | None = None,
                        load_state_model: bool = True) -> tuple[CuGROLearner, TaskProgress | None]:
        """Rebuild the learner (and the in-progress task, for a phase checkpoint) from a directory.

        `config` replaces the stored config (the caller checks that it is compatible); acting needs no
        state model (`load_state_model=False`).
        """
        manifest = read_manifest(path)
        try:
            stored = CuGROConfig.from_record(manifest["config"], f"{path}/manifest.json config")
            learner = cls(config or stored, manifest["method"], log)
            learner.records.extend(TaskRecord.from_dict(t) for t in manifest["tasks"])
            learner.frame = PolicyFrame.from_dict(manifest["frame"], learner.records)
            learner.state_model_tasks = int(manifest["state_model_tasks"])
            learner.history = list(manifest["history"])
            dims = manifest["dims"]
            heads = int(manifest["critic_heads"])
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, CheckpointError):
                raise
            raise CheckpointError(f"checkpoint {path}/manifest.json: malformed: {exc!r}") from exc
        if dims["state_dim"] is not None:
            with_state = load_state_model and "state" in manifest["files"]
            learner._build_models(int(dims["state_dim"]), int(dims["action_dim"]), with_state)
            learner.critic.ensure_heads(heads)
            learner.critic.to(learner.device)
            load_into(learner.behavior, read_weights(path, manifest, "behavior"), f"{path}/behavior.pt")
            load_into(learner.critic, read_weights(path, manifest, "critic"), f"{path}/critic.pt")
            if learner.state_model is not None:
                load_into(learner.state_model, read_weights(path, manifest, "state"), f"{path}/state.pt")
            if learner.one_pass is not None:
                load_into(learner.one_pass, read_weights(path, manifest, "one_pass"), f"{path}/one_pass.pt")
            for model in (learner.behavior, learner.critic, learner.state_model, learner.one_pass):
                if model is not None:
                    model.eval()
        progress = None
        if manifest.get("kind") == "partial":
            progress = TaskProgress.from_dict(manifest["progress"], read_arrays(path, manifest))
        return learner, progress
